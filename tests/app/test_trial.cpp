// Whole trials of the line in the twin (calibration of Section 6.1 included): mode `line`
// chalks along the measured line, and a 3D camera that never delivers costs the relocalization,
// never the flaw. Each trial is a short billet with one long flaw.
#include <gtest/gtest.h>

#include "scenarios/scenario.hpp"
#include "trial.hpp"

using namespace billetmark;

namespace {

app::TrialSpec shortLine(const std::string& mode, const std::vector<std::string>& extra = {}) {
  // A quiet line (no perturbations f(v): a short billet on three rollers is moved by
  // millimetres by them), so that what is left is the method's own error.
  std::vector<std::string> sets = {"billet.length_m=6",
                                   "mode=" + mode,
                                   "perturbations.push_force_sigma_n=[0, 0, 0]",
                                   "perturbations.push_torque_sigma_nm=[0, 0, 0]",
                                   "perturbations.roller_height_sigma_mm=0",
                                   "perturbations.roller_lateral_sigma_mm=0",
                                   "perturbations.roller_eccentricity_sigma_mm=0",
                                   "perturbations.groove_asymmetry_sigma_deg=0"};
  sets.insert(sets.end(), extra.begin(), extra.end());
  app::TrialSpec spec = app::scenarioTrialSpec(
      scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", sets));
  sim::FlawLine f;
  f.face = sim::BilletFace::kA;
  f.across_m = 0.060;
  f.start_m = 1.5;
  f.length_m = 0.40;
  f.width_m = 0.001;
  f.contrast = 0.6;
  spec.flaws = {f};
  return spec;
}

/// The trial of `spec` with the calibration of Section 6.1 found in the twin first; a spec or a
/// calibration that fails is the result's error.
app::TrialResult calibrateAndRun(const app::TrialSpec& spec) {
  app::TrialResult r;
  r.error = spec.validate();
  if (!r.error.empty()) return r;
  const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, 8, 0.0);
  if (!cal.error.empty()) {
    r.error = "calibration: " + cal.error;
    return r;
  }
  return app::runTrial(spec, cal, 1000);
}

}  // namespace

TEST(TrialAccuracy, LineModeChalksAlongTheMeasuredLine) {
  const app::TrialSpec spec = shortLine("line");
  ASSERT_EQ(spec.controller.line_samples, 3);
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value()) << "not detected";
  EXPECT_EQ(f.outcome, "marked") << f.reason;
  EXPECT_EQ(f.record->method, "line");
  // A chalk target in M for each of the three 3D frames (start, middle, end of the flaw); the
  // chalk stays where it is along the line, so they differ by where the line is across the
  // chalk as the flaw passes under it: a straight flaw on a quiet line, within a millimetre.
  ASSERT_EQ(f.record->targets_m.size(), 3u);
  for (const auto& t : f.record->targets_m) EXPECT_LT((t - f.record->targets_m.front()).norm(), 0.001);
  EXPECT_GT(f.record->t_lift_s - f.record->t_press_s, 0.9 * f.truth.length_m / 0.2) << "chalked along its length";
  EXPECT_TRUE(f.deviation.fully_covered);
  EXPECT_LT(f.deviation.mean_abs_dev_m, 0.0005);
  EXPECT_TRUE(r.false_detections.empty());
}

TEST(TrialAccuracy, A3dCameraThatNeverDeliversFallsBackToTheStaticCalibration) {
  const app::TrialResult r = calibrateAndRun(shortLine("fused", {"sensors.camera3d_fail_probability=1"}));
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value());
  EXPECT_EQ(f.outcome, "marked_fallback");
  EXPECT_NE(f.reason.find("3D acquisition failed"), std::string::npos) << f.reason;
  EXPECT_GT(f.chalk_points, 0) << "the flaw is still chalked";
}
