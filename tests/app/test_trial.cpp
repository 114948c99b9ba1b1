// Whole trials of the line in the twin (calibration of Section 6.1 included): mode `line`
// chalks along the measured line, and a 3D camera that never delivers costs the relocalization,
// never the flaw. Each trial is a short billet with one long flaw.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <iomanip>
#include <iterator>
#include <limits>
#include <sstream>
#include <thread>

#include "scenarios/config_error.hpp"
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

/// n flaws 120 mm long, faces alternating from A, the k-th starting 0.4 m + k spacing_m behind the
/// head, across0_m + k across_step_m across and width0_m + k width_step_m wide.
std::vector<sim::FlawLine> spacedFlaws(int n, double spacing_m, double across0_m, double across_step_m,
                                       double width0_m, double width_step_m) {
  std::vector<sim::FlawLine> flaws;
  for (int k = 0; k < n; ++k) {
    sim::FlawLine f;
    f.id = k + 1;
    f.face = k % 2 ? sim::BilletFace::kB : sim::BilletFace::kA;
    f.across_m = across0_m + across_step_m * k;
    f.start_m = 0.4 + spacing_m * k;
    f.length_m = 0.12;
    f.width_m = width0_m + width_step_m * k;
    f.contrast = 0.6;
    flaws.push_back(f);
  }
  return flaws;
}

/// The trial of `spec` with the calibration of Section 6.1 found in the twin first; a spec or a
/// calibration that fails is the result's error.
app::TrialResult calibrateAndRun(const app::TrialSpec& spec, std::uint64_t seed = 1000) {
  app::TrialResult r;
  r.error = spec.validate();
  if (!r.error.empty()) return r;
  // A quiet line's rollers are all alike: every placement of the calibration billet rests it
  // the same way, so one is enough.
  app::CalibrationProcedure one_placement;
  one_placement.placements = 1;
  const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, one_placement);
  if (!cal.error.empty()) {
    r.error = "calibration: " + cal.error;
    return r;
  }
  return app::runTrial(spec, cal, seed);
}

/// Where a flaw's chalk line began, before the detected start (negative: before), and ended, past
/// the detected end, m: what the controller plans (the overdraw either side). The deviation's
/// offsets are against the true flaw. `f` must have a record.
double chalkStartPastDetected(const app::FlawResult& f) {
  return f.truth.start_m + f.deviation.start_offset_m - f.record->detection.start_mm * 1e-3;
}
double chalkEndPastDetected(const app::FlawResult& f) {
  return f.truth.start_m + f.truth.length_m + f.deviation.end_offset_m -
         (f.record->detection.start_mm + f.record->detection.length_mm) * 1e-3;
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

TEST(TrialAccuracy, ATrainComesOntoTheLineAtItsGapAndEveryBilletIsMarked) {
  // Three 6 m billets 0.5 m apart, the same flaw on each. They come onto the twin one by one,
  // each gap_m behind the one before, and leave its physics past the chalk: each flaw is
  // chalked one billet and one gap of travel after the one before.
  app::TrialSpec spec = shortLine("fused");
  spec.billets = 3;
  spec.gap_m = 0.5;
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 3u);
  for (const std::string& a : r.alarms) {
    EXPECT_EQ(a.find("never came onto the line"), std::string::npos) << a;
    EXPECT_EQ(a.find("did not clear the chalk station"), std::string::npos) << a;
  }
  for (int b = 0; b < 3; ++b) {
    const app::FlawResult& f = r.flaws[static_cast<size_t>(b)];
    EXPECT_EQ(f.billet, b);
    ASSERT_TRUE(f.record.has_value()) << "billet " << b << ": " << f.reason;
    EXPECT_EQ(f.outcome, "marked") << f.reason;
    EXPECT_TRUE(f.deviation.fully_covered) << "billet " << b;
    if (b > 0) {
      const double every_s = (6.0 + 0.5) / 0.2;
      EXPECT_NEAR(f.record->t_press_s - r.flaws[static_cast<size_t>(b - 1)].record->t_press_s, every_s, 0.5)
          << "billet " << b;
    }
  }
  EXPECT_TRUE(r.false_detections.empty());
}

// Flaws from a few millimetres behind a billet's head and to a few millimetres before its tail,
// on a train of four. The 2D cameras are triggered by encoder E1's travel, and E1's wheel rolls
// on the billet: it stands still in the gap between two billets. The trigger's count starts
// again at each head, with a frame there, and the wheel stands at the detection eye (the
// cameras' row 0), so that it counts the whole billet and the frames run on until its tail has
// passed them. Before, the first 43-52 mm and the last 57 mm of every billet were in no frame:
// the billet's length was read 57 mm short (the wheel, 57 mm upstream of the eye, left it first),
// these two flaws were cut by as much, and the one on the last billet was completed only when
// the run ended, and left unmarked. The frame the eye's edge triggers is exposed up to a
// controller tick before the controller reads the eye and E1 (its count short of the head's):
// it is the new billet's all the same (on a train of 20, billets 3 on lost their first 99 mm).
TEST(TrialAccuracy, FlawsAtAHeadAndATailAreSeenWholeOnEveryBilletOfATrain) {
  app::TrialSpec spec = shortLine("fused");
  sim::FlawLine head = spec.flaws[0];
  head.face = sim::BilletFace::kB;
  head.start_m = 0.005;
  head.length_m = 0.30;
  sim::FlawLine tail = spec.flaws[0];
  tail.start_m = 5.595;  // its end 5 mm before the 6 m billet's tail
  spec.flaws = {head, tail};
  spec.billets = 4;
  spec.gap_m = 0.5;
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 8u);
  for (const std::string& a : r.alarms) EXPECT_EQ(a.find("in no frame"), std::string::npos) << a;
  for (const app::FlawResult& f : r.flaws) {
    SCOPED_TRACE("billet " + std::to_string(f.billet) + ", flaw from " + std::to_string(f.truth.start_m) + " m");
    ASSERT_TRUE(f.record.has_value()) << f.reason;
    EXPECT_NEAR(f.record->detection.start_mm, f.truth.start_m * 1e3, 3.0);
    EXPECT_NEAR(f.record->detection.length_mm, f.truth.length_m * 1e3, 6.0);
    EXPECT_NE(f.outcome, "unmarked") << f.reason;
    EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
  }
  EXPECT_TRUE(r.false_detections.empty());

  // The line as it was: the wheel 57 mm upstream of the eye, the trigger's count running on
  // through the gap. The stretches in no frame are said, per camera and billet.
  spec.line.trigger_from_head = false;
  spec.line.e1_at_detection_eye = false;
  spec.billets = 2;
  const app::TrialResult was = calibrateAndRun(spec);
  ASSERT_EQ(was.error, "");
  // E1 stands still for the last 57 mm of each billet: the controller says so, and reads the
  // length with that travel (the tail flaw is still not cut short of its end by the length).
  // It takes the travel from E1's count at the tail against its last frame's, with the tail's
  // passing known to a controller tick: to within a millimetre.
  int first = 0, last = 0, stood = 0;
  for (const std::string& a : was.alarms) {
    first += a.find("mm from its head were in no frame") != std::string::npos;
    const size_t at = a.find("mm to its tail at ");
    if (at != std::string::npos && a.find("mm) were in no frame", at) != std::string::npos) {
      ++last;
      EXPECT_NEAR(std::stod(a.substr(at + 18)), 6000.0, 1.0) << a;
    }
    stood += a.find("its wheel left the billet first") != std::string::npos;
  }
  EXPECT_EQ(first, 4) << "the heads' first stretch, on both cameras";
  EXPECT_EQ(last, 4) << "the tails' last stretch, on both cameras";
  EXPECT_EQ(stood, 2) << "once per billet";
}

// A creeping line: at 0.03 m/s, with an E1 of 318 counts a metre (200 pulses a revolution, no
// quadrature), E1's count changes every 0.1 s, less often than `e1_standstill_s` (50 ms). When
// the detection eye sees the tail, E1 has stood still for up to 0.1 s with the wheel still on
// the billet; the billet moved on by a count at most meanwhile. That is not a wheel that left
// the billet first (which moves it on by more than two counts): no alarm. Without that guard
// the controller says so on this seed ("encoder e1 stood still for 0.09 s ... its wheel left the
// billet first"), and adds the travel to the billet's length.
TEST(TrialAccuracy, ACreepingLinesStillCountIsNotAWheelThatLeftTheBillet) {
  app::TrialSpec spec = shortLine("fused", {"line.speed_m_s=0.03"});
  sim::EncoderConfig& e1 = spec.line.twin.encoders.at(0);
  ASSERT_EQ(e1.name, "E1");
  e1.pulses_per_revolution = 200;
  e1.counts_per_pulse = 1;
  const double counts_per_m = e1.countsPerMetre();
  ASSERT_LT(spec.line.twin.line.roller_surface_speed_m_s * counts_per_m * spec.controller.e1_standstill_s, 1.0)
      << "E1 must count less often than the standstill time";
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  for (const std::string& a : r.alarms) EXPECT_EQ(a.find("its wheel left the billet first"), std::string::npos) << a;
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value()) << f.reason;
  // The quiet line's tolerances (3 mm on the start, 6 mm on the length) and two of E1's counts
  // (6.3 mm), its quantization at the head and the tail.
  EXPECT_NEAR(f.record->detection.start_mm, f.truth.start_m * 1e3, 2e3 / counts_per_m + 3.0);
  EXPECT_NEAR(f.record->detection.length_mm, f.truth.length_m * 1e3, 2e3 / counts_per_m + 6.0);
}

// E1's wheel slips 1.2% of the travel (a wet wheel) and E2's does not: the flaw 3.5 m behind
// the head is reported 42 mm short of where it starts, and tracked to the chalk by E2 from there,
// so the chalk starts and ends that much early. The audit matches the reported flaw to the true
// one by their extents and shows the slip as the chalk's start and end offsets. Before, it
// matched by the start within 30 mm: the flaw was "not detected" and its report a false
// detection, though the chalk lay on it.
TEST(TrialAccuracy, AnEncoderThatSlipsShowsAsTheChalksOffsetsNotAsAFlawMissed) {
  app::TrialSpec spec = shortLine("fused", {"sensors.e1_slip_fraction=0.012"});
  spec.flaws[0].start_m = 3.5;
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value()) << f.reason;
  EXPECT_TRUE(r.false_detections.empty());
  const double short_by_mm = f.truth.start_m * 1e3 - f.record->detection.start_mm;
  EXPECT_NEAR(short_by_mm, 0.012 * f.truth.start_m * 1e3, 5.0);
  EXPECT_GT(short_by_mm, 30.0) << "beyond the audit's old gate on the start";
  EXPECT_EQ(f.outcome, "marked") << f.reason;
  // The chalk starts the overdraw before the reported start, and ends it past the reported end.
  EXPECT_NEAR(f.deviation.start_offset_m, -short_by_mm * 1e-3 - spec.controller.overdraw_m, 0.006);
  EXPECT_LT(f.deviation.end_offset_m, 0.0) << "the chalk ends short of the true end";
  EXPECT_FALSE(f.deviation.fully_covered) << f.deviation.covered_fraction;
  EXPECT_LT(f.deviation.mean_abs_dev_m, 0.001) << "across the face the chalk is on the flaw";
}

// The same slip of E1, 1%, on a 14 m billet, with line.e1_scale_from_e2: while both wheels roll
// on the billet (its head past E2 at the 3D camera, its tail not yet past E1), E1's travel per
// metre of E2's is measured, and the billet is tracked past the 3D camera in E1's units. A flaw
// 9 m behind the head, reported 90 mm short of its start, is chalked from the overdraw before
// it as on a line whose wheels do not slip; without the scale the chalk starts 90 mm early.
TEST(TrialAccuracy, E1sScaleMeasuredAgainstE2TakesItsSlipOutOfTheTracking) {
  const std::vector<std::string> slip = {"billet.length_m=14", "sensors.e1_slip_fraction=0.01",
                                         "sensors.e2_slip_fraction=0.001"};
  std::vector<std::string> scaled = slip;
  scaled.push_back("line.e1_scale_from_e2=true");
  for (const bool on : {false, true}) {
    SCOPED_TRACE(on ? "scaled" : "unscaled");
    app::TrialSpec spec = shortLine("fused", on ? scaled : slip);
    spec.flaws[0].start_m = 9.0;
    const app::TrialResult r = calibrateAndRun(spec);
    ASSERT_EQ(r.error, "");
    for (const std::string& a : r.alarms) ADD_FAILURE() << a;
    ASSERT_EQ(r.flaws.size(), 1u);
    const app::FlawResult& f = r.flaws[0];
    ASSERT_TRUE(f.record.has_value()) << f.reason;
    EXPECT_EQ(f.outcome, "marked") << f.reason;
    EXPECT_NEAR(f.truth.start_m * 1e3 - f.record->detection.start_mm, 90.0, 5.0) << "E1 reports it short";
    if (on) {
      // (1 - 0.01) / (1 - 0.001), to E1's and E2's quantization over the metres they shared.
      EXPECT_NEAR(f.record->e1_per_e2, 0.99 / 0.999, 2e-4);
      // What is left: E2's slip over the chalk offset (1.8 mm), and the quiet line's millimetre.
      EXPECT_NEAR(f.deviation.start_offset_m, -spec.controller.overdraw_m, 0.004);
      EXPECT_NEAR(f.deviation.end_offset_m, spec.controller.overdraw_m, 0.004);
      EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
    } else {
      EXPECT_EQ(f.record->e1_per_e2, 1.0);
      EXPECT_LT(f.deviation.start_offset_m, -0.080);
      EXPECT_FALSE(f.deviation.fully_covered) << f.deviation.covered_fraction;
    }
  }
}

// E1's wheel slips 1.2% again, and the flaw 2 m behind the head is reported 24 mm short. At the
// 3D camera the descriptor finds its start 24 mm further along the billet than the encoders put
// it, and as close as ever across. Eq. 6 as written (the 3D distance) refuses that P_sif, and
// the chalk comes 24 mm early; with fusion.along_from_descriptor (across the billet only, and a
// window reaching 40 mm along) it is taken, the arm presses where the start is, and the chalk
// covers the flaw from the overdraw before it.
TEST(TrialAccuracy, TheDescriptorsPlaceAlongTheBilletTakesTheEncodersErrorOut) {
  for (const bool on : {false, true}) {
    SCOPED_TRACE(on ? "along from the descriptor" : "Eq. 6 as written");
    app::TrialSpec spec = shortLine("fused", {"sensors.e1_slip_fraction=0.012", "descriptor.search_half_along_mm=40",
                                              std::string("fusion.along_from_descriptor=") + (on ? "true" : "false")});
    spec.flaws[0].start_m = 2.0;
    const app::TrialResult r = calibrateAndRun(spec);
    ASSERT_EQ(r.error, "");
    ASSERT_EQ(r.flaws.size(), 1u);
    const app::FlawResult& f = r.flaws[0];
    ASSERT_TRUE(f.record.has_value()) << f.reason;
    EXPECT_EQ(f.outcome, "marked") << f.reason;
    const double short_by_mm = f.truth.start_m * 1e3 - f.record->detection.start_mm;
    EXPECT_NEAR(short_by_mm, 24.0, 4.0) << "E1 reports it short";
    ASSERT_TRUE(f.record->sif_along_m.has_value()) << "the descriptor matched the start";
    EXPECT_NEAR(*f.record->sif_along_m * 1e3, short_by_mm, 1.5) << "it lies where the flaw starts";
    if (on) {
      EXPECT_EQ(f.record->fusion_branch, "descriptor");
      EXPECT_NEAR(f.deviation.start_offset_m, -spec.controller.overdraw_m, 0.002);
      EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
    } else {
      EXPECT_EQ(f.record->fusion_branch, "projection_disagree");
      EXPECT_NEAR(f.deviation.start_offset_m, -short_by_mm * 1e-3 - spec.controller.overdraw_m, 0.003);
      EXPECT_FALSE(f.deviation.fully_covered) << f.deviation.covered_fraction;
    }
    EXPECT_LT(f.deviation.mean_abs_dev_m, 0.001) << "across the face the chalk is on the flaw";
  }
}

// A scale beyond line.e1_scale_max_deviation (E1 slips 2%, the limit set to 1%) is a fault of the
// wheels, not a scale to track by: said once, and the billet tracked by E2 unscaled. A billet
// shorter than the stations' distance has no stretch under both wheels and is not rescaled.
TEST(TrialAccuracy, AnE1ScaleBeyondItsLimitIsSaidAndNotUsed) {
  app::TrialSpec spec =
      shortLine("fused", {"billet.length_m=14", "sensors.e1_slip_fraction=0.02", "line.e1_scale_from_e2=true",
                          "line.e1_scale_max_deviation=0.01"});
  spec.flaws[0].start_m = 6.0;
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  int said = 0;
  for (const std::string& a : r.alarms) {
    if (a.find("disagree on billet 0") == std::string::npos) continue;
    ++said;
    EXPECT_NE(a.find("e1 read 2.00% less than e2 over"), std::string::npos) << a;
    EXPECT_NE(a.find("beyond the 1.00% limit"), std::string::npos) << a;
    EXPECT_NE(a.find("tracked by e2's count unscaled"), std::string::npos) << a;
  }
  EXPECT_EQ(said, 1) << "once for the billet";
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value()) << f.reason;
  EXPECT_EQ(f.outcome, "marked") << f.reason;
  EXPECT_EQ(f.record->e1_per_e2, 1.0);
  EXPECT_NE(f.record->e1_scale_note.find("refused"), std::string::npos) << f.record->e1_scale_note;
  // Tracked unscaled: the chalk comes 2% of the 6 m early.
  EXPECT_NEAR(f.deviation.start_offset_m, -0.02 * f.truth.start_m - spec.controller.overdraw_m, 0.006);

  app::TrialSpec short_billet = shortLine("fused", {"sensors.e1_slip_fraction=0.01", "line.e1_scale_from_e2=true"});
  const app::TrialResult s = calibrateAndRun(short_billet);
  ASSERT_EQ(s.error, "");
  ASSERT_EQ(s.flaws.size(), 1u);
  const app::FlawResult& g = s.flaws[0];
  ASSERT_TRUE(g.record.has_value()) << g.reason;
  EXPECT_EQ(g.outcome, "marked") << g.reason;
  EXPECT_EQ(g.record->e1_per_e2, 1.0);
  EXPECT_NE(g.record->e1_scale_note.find("not measured"), std::string::npos) << g.record->e1_scale_note;
  EXPECT_NEAR(g.deviation.start_offset_m, -0.01 * g.truth.start_m - short_billet.controller.overdraw_m, 0.005);
}

// E1's wheel 0.3 m upstream of the detection eye (not where it belongs): it leaves the billet
// 0.3 m of travel before the eye sees the tail, and stands still while E2 goes on. That stretch
// is not E1's travel: the scale is measured up to where E1 last moved, and is E1's slip's, not
// 0.3 m in 4 m lower (which is also beyond the 5% limit, and would be refused).
TEST(TrialAccuracy, AnE1ScaleIsNotTakenOverTheStretchItsWheelStoodStill) {
  app::TrialSpec spec = shortLine("fused", {"billet.length_m=14", "sensors.e1_slip_fraction=0.01",
                                            "sensors.e1_at_detection_eye=false", "line.e1_scale_from_e2=true"});
  spec.line.twin.encoders.at(0).y_m = -0.3;
  spec.flaws[0].start_m = 9.0;
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  for (const std::string& a : r.alarms) EXPECT_EQ(a.find("disagree"), std::string::npos) << a;
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value()) << f.reason;
  EXPECT_EQ(f.outcome, "marked") << f.reason;
  EXPECT_NEAR(f.record->e1_per_e2, 0.99, 2e-4) << f.record->e1_scale_note;
  EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
}

// 2D frames triggered further apart than they reach along the billet (about 100 mm each): the
// stretches between them are in no frame, and the run says so, once per camera and billet.
// Before, nothing did: on the nominal billet, every 150 mm, 1 of 4 flaws was missed, none fully
// covered, and 3 false detections came, without an alarm.
TEST(TrialAccuracy, FramesTriggeredFurtherApartThanTheyReachAreSaid) {
  app::TrialSpec spec = shortLine("fused", {"sensors.trigger_every_mm=150"});
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  int said = 0;
  for (const std::string& a : r.alarms) {
    if (a.find("between frames") == std::string::npos) continue;
    ++said;
    EXPECT_NE(a.find("were in no frame"), std::string::npos) << a;
    EXPECT_NE(a.find("billet 0"), std::string::npos) << a;
  }
  EXPECT_EQ(said, 2) << "one for each camera";
}

// A flaw whose end lies within the chalk offset of the tail: the tail leaves encoder E2 (at the
// 3D camera) before the stroke ends, and E2 then rolls on nothing. Before, the billet's travel
// froze with E2's count, the stroke never ended and the flaw was left "the run ended before the
// flaw was marked" (on a line of billets E2 would have counted the next billet's travel, and the
// gap not at all). It is now tracked from the tail on by the line speed E2 measured last, marked,
// and said to be a fallback, with how far it was carried so.
TEST(TrialAccuracy, AFlawNearTheTailIsCarriedPastEncoderE2ByTheLineSpeed) {
  app::TrialSpec spec = shortLine("fused");
  spec.flaws[0].start_m = 4.2;  // its end 1.4 m before the tail, the chalk 1.8 m past E2
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value()) << "not detected";
  EXPECT_EQ(f.outcome, "marked_fallback") << f.reason;
  EXPECT_NE(f.reason.find("tail left encoder E2"), std::string::npos) << f.reason;
  EXPECT_EQ(f.record->method, "fused");
  EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
  EXPECT_LT(f.deviation.mean_abs_dev_m, 0.0005);
  // And the same flaw 2 m further up the billet, its stroke done before the tail reaches E2.
  spec.flaws[0].start_m = 2.2;
  const app::TrialResult before = calibrateAndRun(spec);
  ASSERT_EQ(before.error, "");
  ASSERT_EQ(before.flaws.size(), 1u);
  EXPECT_EQ(before.flaws[0].outcome, "marked") << before.flaws[0].reason;
}

TEST(TrialDescriptor, MatchesTheTwinsFramesAroundEveryFlawStart) {
  // Eqs. 2-3 on what the twin renders: D_2d from the MT camera's frame under UV (the particle
  // line, its halo, the texture at the 2D camera's 0.09 mm pixel) against the 3D camera's
  // intensity (the cleaned face under its own light, 0.4-0.55 mm pixels, seen at 45 degrees).
  // Twelve flaws of every width on a quiet line; the descriptor matches around most starts (the
  // build that faded the grain out of the 3D camera's view matched about one in five), and its
  // P_sif lies where P_proj does across the face (P_proj is good to about 0.1 mm there).
  app::TrialSpec spec = shortLine("fused");
  spec.flaws = spacedFlaws(12, 0.3, 0.025, 0.008, 0.0005, 0.00015);
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 12u);
  int matched = 0;
  for (const app::FlawResult& f : r.flaws) {
    ASSERT_TRUE(f.record.has_value()) << "flaw " << f.truth.id << " not detected";
    ASSERT_EQ(f.outcome, "marked") << "flaw " << f.truth.id << ": " << f.reason;
    const line::FlawRecord& rec = *f.record;
    ASSERT_TRUE(rec.p_proj_cam.has_value());
    if (!rec.p_sif_cam) continue;
    ++matched;
    EXPECT_LE(rec.descriptor_distance, spec.controller.descriptor.h1);
    // A match anywhere else in the +-8 mm window would be millimetres off; along the billet
    // P_sif may correct P_proj by what the encoders' transport got wrong (about a millimetre).
    EXPECT_LT((*rec.p_sif_cam - *rec.p_proj_cam).norm(), 0.003) << "flaw " << f.truth.id;
    if (rec.fusion_branch == "descriptor") {
      ASSERT_TRUE(f.budget.has_value());
      EXPECT_LT(std::abs(f.budget->relocalization_mm), 0.5) << "flaw " << f.truth.id;
    }
  }
  EXPECT_GE(matched, 8) << "of 12 flaw starts (10 on this build)";
}

// The 3D camera is triggered at the first tick (5 ms) at which a start has reached y_3d = 0: at
// 1 m/s the start has then passed the plane by up to 5 mm. P_proj is placed where the encoders
// put the start, so Eq. 6 compares the descriptor's start with the start, not with a point up to
// 5 mm into the flaw (which failed h2 = 1 mm on most of these flaws), and the arm's target goes
// back to the plane, where the press timing brings the start.
TEST(TrialAccuracy, AFrameExposedAfterTheStartPassedThePlaneIsJudgedWhereTheStartIs) {
  app::TrialSpec spec = shortLine("fused", {"line.speed_m_s=1"});
  const double speed = 1.0;
  // 0.8 m apart: the camera (0.7 s a frame) is free for each; the last ends 2 m before the tail,
  // so that E2 still reads the billet when its stroke ends.
  spec.flaws = spacedFlaws(5, 0.8, 0.035, 0.012, 0.001, 0.0);
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 5u);
  int matched = 0, past_h2 = 0;
  for (const app::FlawResult& f : r.flaws) {
    SCOPED_TRACE("flaw " + std::to_string(f.truth.id));
    ASSERT_TRUE(f.record.has_value()) << "not detected";
    ASSERT_EQ(f.outcome, "marked") << f.reason;
    const line::FlawRecord& rec = *f.record;
    ASSERT_TRUE(rec.start_past_plane_m.has_value());
    EXPECT_GE(*rec.start_past_plane_m, 0.0);
    EXPECT_LE(*rec.start_past_plane_m, speed * spec.controller.tick_s + 1e-4) << "a tick's travel at most";
    if (*rec.start_past_plane_m > spec.controller.fusion.h2_m) ++past_h2;
    ASSERT_TRUE(rec.p_proj_cam && rec.p_cam);
    EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
    if (!rec.p_sif_cam) continue;
    ++matched;
    EXPECT_LT((*rec.p_sif_cam - *rec.p_proj_cam).norm(), 0.0015) << "P_sif where P_proj puts the start";
    EXPECT_EQ(rec.fusion_branch, "descriptor");
    ASSERT_TRUE(rec.sif_along_m.has_value());
    EXPECT_LT(std::abs(*rec.sif_along_m), 0.0015) << "the encoders are right on a quiet line";
    // The target the calibration maps is back on y_3d = 0, within the descriptor's place along.
    EXPECT_LT(std::abs(rec.p_cam->y()), 0.0015);
  }
  EXPECT_GE(past_h2, 2) << "the premise: starts more than h2 past the plane";
  EXPECT_GE(matched, 3) << "of 5 flaw starts";
}

// A 3D camera that exposes some time after its trigger (a real camera's latency; here 30 ms, at
// 1 m/s 30 mm of travel) shows the start that much further past y_3d = 0 than the trigger's tick
// put it. Its frame's timestamp says when it was exposed, and P_proj is placed by the travel to
// then: the descriptor's start is found where P_proj puts it, and the chalk still covers.
TEST(TrialAccuracy, AFrameExposedAfterItsTriggerIsJudgedByTheTravelToItsExposure) {
  const double speed = 1.0, delay_s = 0.030;
  app::TrialSpec spec = shortLine("fused", {"line.speed_m_s=1", "sensors.camera3d_exposure_delay_ms=30"});
  spec.flaws = spacedFlaws(5, 0.8, 0.035, 0.012, 0.001, 0.0);
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 5u);
  int matched = 0;
  for (const app::FlawResult& f : r.flaws) {
    SCOPED_TRACE("flaw " + std::to_string(f.truth.id));
    ASSERT_TRUE(f.record.has_value()) << "not detected";
    ASSERT_EQ(f.outcome, "marked") << f.reason;
    const line::FlawRecord& rec = *f.record;
    EXPECT_NEAR(rec.t_exposure_s - rec.t_capture_s, delay_s, spec.line.twin.physics.time_step_s + 1e-9)
        << "the frame's timestamp is its exposure";
    ASSERT_TRUE(rec.start_past_plane_m.has_value());
    EXPECT_GE(*rec.start_past_plane_m, speed * delay_s - 1e-3) << "the travel from the trigger to the exposure";
    EXPECT_LE(*rec.start_past_plane_m, speed * (delay_s + spec.controller.tick_s) + 1e-3);
    EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
    EXPECT_LT(f.deviation.mean_abs_dev_m, 0.001);
    ASSERT_TRUE(rec.p_proj_cam && rec.p_cam);
    if (!rec.p_sif_cam) continue;
    ++matched;
    EXPECT_LT((*rec.p_sif_cam - *rec.p_proj_cam).norm(), 0.0015) << "P_sif where P_proj puts the start";
    ASSERT_TRUE(rec.sif_along_m.has_value());
    EXPECT_LT(std::abs(*rec.sif_along_m), 0.0015);
    EXPECT_LT(std::abs(rec.p_cam->y()), 0.0015) << "the target back on y_3d = 0";
  }
  EXPECT_GE(matched, 3) << "of 5 flaw starts";
}

// A 3D camera that exposes 5 ms after its trigger while its frames are stamped with the
// trigger's time (a site file that does not give its delay): the descriptor finds each start
// 5 mm past where the encoders put it at 1 m/s, and the median over its matches says the
// exposure is 5 ms later than the timestamps, which is what `billetmark line` prints to
// correct exposure_delay_ms by. With the delay in the timestamps it says about 0.
TEST(TrialAccuracy, ADelayLeftOutOfThe3dFramesTimestampsIsMeasuredByTheDescriptor) {
  for (const bool stamped : {false, true}) {
    SCOPED_TRACE(stamped ? "stamped with the exposure" : "stamped with the trigger");
    app::TrialSpec spec = shortLine("fused", {"line.speed_m_s=1", "sensors.camera3d_exposure_delay_ms=5",
                                              std::string("sensors.camera3d_stamps_exposure=") + (stamped ? "true" : "false")});
    spec.flaws = spacedFlaws(5, 0.8, 0.035, 0.012, 0.001, 0.0);
    const app::TrialResult r = calibrateAndRun(spec);
    ASSERT_EQ(r.error, "");
    std::vector<const line::FlawRecord*> records;
    for (const app::FlawResult& f : r.flaws) {
      ASSERT_TRUE(f.record.has_value());
      EXPECT_NEAR(f.record->capture_speed_m_s, 1.0, 0.01);
      records.push_back(&*f.record);
    }
    const line::DescriptorAlong a = line::descriptorAlong(records);
    ASSERT_GE(a.matches, 3) << "of 5 flaw starts";
    EXPECT_NEAR(a.exposure_ms, stamped ? 0.0 : 5.0, 1.0);
    EXPECT_NEAR(a.median_mm, stamped ? 0.0 : -5.0, 1.0) << "+ toward the tail: the start lies further on";
  }
}

// marking.fallback_margin_mm: with a margin as long as the way from the 3D camera to the chalk
// no 3D result can come in time, and the flaw is marked from the static calibration, saying so.
TEST(TrialAccuracy, AFallbackMarginLongerThanTheWayToTheChalkMarksFromTheStaticCalibration) {
  const app::TrialResult r = calibrateAndRun(shortLine("fused", {"marking.fallback_margin_mm=1900"}));
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  ASSERT_TRUE(f.record.has_value());
  EXPECT_EQ(f.outcome, "marked_fallback");
  EXPECT_EQ(f.reason, "relocalization not ready when the flaw reached the chalk");
  EXPECT_TRUE(f.record->late);
  EXPECT_GT(f.chalk_points, 0) << "the flaw is still chalked";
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

// A billet thrown off the table measured nothing: the trial fails by name, instead of
// reporting its flaw as missed by the 2D cameras.
TEST(TrialAccuracy, ABilletThrownOffTheTableFailsTheTrial) {
  const app::TrialResult r = calibrateAndRun(shortLine("fused", {"perturbations.push_force_sigma_n=[100000, 0, 0]"}));
  EXPECT_NE(r.error.find("left the roller table"), std::string::npos) << r.error;
}

// The calibration's own billet fallen through the table (contacts far too soft to hold it):
// the calibration fails by name, before any dot is counted missing.
TEST(TrialAccuracy, ACalibrationBilletFallenThroughTheTableFailsTheCalibrationByName) {
  app::TrialSpec spec = shortLine("fused");
  spec.line.twin.physics.contact_stiffness_n_m = 1.0e3;
  spec.line.twin.physics.contact_damping_n_s_m = 1.0e2;
  ASSERT_EQ(spec.line.validate(), "") << "the twin takes such contacts; the calibration must catch the fall";
  app::CalibrationProcedure one_placement;
  one_placement.placements = 1;
  const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, one_placement);
  EXPECT_EQ(cal.error.rfind("calibration: the twin's billet", 0), 0u) << cal.error;
  EXPECT_NE(cal.error.find("left the roller table"), std::string::npos) << cal.error;
  EXPECT_NE(cal.error.find("fallen through"), std::string::npos) << cal.error;
}

TEST(TrialAccuracy, ALongFlawIsReportedWithoutDuplicatesBesideIt) {
  // A 12.8 m line on a 14 m billet. Where its brightness dips for longer than the dash bridge it
  // is reported in pieces, one after the other; a short track seen beside it (a second peak
  // where it dips) is a piece of it, never a second line at the same place.
  app::TrialSpec spec = shortLine("fused", {"billet.length_m=14"});
  spec.flaws[0].start_m = 0.5;
  spec.flaws[0].length_m = 12.8;
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 1u);
  ASSERT_TRUE(r.flaws[0].record.has_value());
  std::vector<std::pair<double, double>> spans;  // along, mm, of every line reported near x_2d 60
  auto add = [&](const pipeline::DetectedFlaw& d) {
    if (std::abs(d.x2d_mm - 60.0) < 3.0) spans.emplace_back(d.start_mm, d.start_mm + d.length_mm);
  };
  add(r.flaws[0].record->detection);
  for (const auto& f : r.false_detections) add(f.detection);
  std::sort(spans.begin(), spans.end());
  ASSERT_FALSE(spans.empty());
  EXPECT_GT(spans.front().second - spans.front().first, 5000.0) << "the first piece holds most of the line";
  for (size_t i = 1; i < spans.size(); ++i) {
    EXPECT_GE(spans[i].first, spans[i - 1].second) << "piece " << i << " at " << spans[i].first
                                                    << " mm lies beside the one before (to " << spans[i - 1].second << " mm)";
  }
}

TEST(TrialAccuracy, APieceOfALineThatEndsWithItIsNotASecondFlaw) {
  // Trial 8 of `run --scenario nominal.yaml --set flaws.per_billet=16` (seed 1008). Its flaw on
  // face A at 120.8 mm across, 496-798 mm along, is seen as a wide track over its whole length
  // and a narrow one from 565 mm on; the wide one ends a strip before the narrow one. They are
  // one line: no second flaw may be reported on it.
  const app::TrialSpec spec = app::scenarioTrialSpec(scenarios::loadScenario(
      std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {"flaws.per_billet=16"}));
  const app::TrialResult r = calibrateAndRun(spec, 1008);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 16u);
  for (const line::FlawRecord& f : r.false_detections) {
    const pipeline::DetectedFlaw& d = f.detection;
    for (const app::FlawResult& t : r.flaws) {
      const bool same_face = (t.truth.face == sim::BilletFace::kA) == (d.face == pipeline::Face::kA);
      const bool same_x = std::abs(t.truth.across_m * 1e3 - d.x2d_mm) < 3.0;
      const bool overlaps = d.start_mm < (t.truth.start_m + t.truth.length_m) * 1e3 && d.start_mm + d.length_mm > t.truth.start_m * 1e3;
      EXPECT_FALSE(same_face && same_x && overlaps)
          << "a second flaw reported on the true one at " << t.truth.start_m * 1e3 << " mm: x_2d " << d.x2d_mm
          << " mm, from " << d.start_mm << " mm";
    }
  }
  EXPECT_TRUE(r.false_detections.empty());
}

TEST(TrialAccuracy, AShortFlawSeenInOverlappingPiecesIsOneFlaw) {
  // Trial 10 of `run --scenario nominal.yaml --set flaws.per_billet=16` (seed 1010). Its first
  // flaw, 53 mm long on face B at 38.9 mm across, is seen as a wide piece (a clump on the line
  // widens it) overlapping a narrow one by 3 mm; each alone is shorter than a flaw may be.
  const app::TrialSpec spec = app::scenarioTrialSpec(scenarios::loadScenario(
      std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {"flaws.per_billet=16"}));
  const app::TrialResult r = calibrateAndRun(spec, 1010);
  ASSERT_EQ(r.error, "");
  ASSERT_FALSE(r.flaws.empty());
  const app::FlawResult* f = nullptr;
  for (const app::FlawResult& t : r.flaws) {
    if (std::abs(t.truth.across_m * 1e3 - 38.9) < 0.5 && std::abs(t.truth.start_m * 1e3 - 1577.3) < 1.0) f = &t;
  }
  ASSERT_NE(f, nullptr) << "the trial's flaws changed: this test needs its flaw again";
  ASSERT_TRUE(f->record.has_value()) << f->reason;
  EXPECT_EQ(f->outcome, "marked");
  EXPECT_NEAR(f->record->detection.length_mm, f->truth.length_m * 1e3, 10.0);
  EXPECT_TRUE(f->deviation.fully_covered);
  EXPECT_TRUE(r.false_detections.empty());
}

TEST(TrialAccuracy, AFlawTheDetectorRejectedSaysAsWhat) {
  // A 400 mm flaw, with the detector told that lines shorter than 450 mm are scratches: it is
  // not detected, and the report says what the detector made of the line at its place. The
  // control: with the default minimum the same flaw is detected.
  app::TrialSpec spec = shortLine("fused");
  spec.controller.detection.min_length_mm = 450.0;
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 1u);
  const app::FlawResult& f = r.flaws[0];
  EXPECT_FALSE(f.record.has_value());
  EXPECT_EQ(f.outcome, "unmarked");
  ASSERT_TRUE(f.rejected_as.has_value()) << f.reason;
  EXPECT_EQ(f.rejected_as->reason, pipeline::RejectReason::kTooShort);
  EXPECT_NEAR(f.rejected_as->length_mm, 400.0, 15.0);
  EXPECT_NEAR(f.rejected_as->x2d_mm, 60.0, 1.0);
  EXPECT_NE(f.reason.find("rejected as too_short"), std::string::npos) << f.reason;
  EXPECT_FALSE(r.rejected.empty());

  const app::TrialResult control = calibrateAndRun(shortLine("fused"));
  ASSERT_EQ(control.error, "");
  ASSERT_EQ(control.flaws.size(), 1u);
  EXPECT_TRUE(control.flaws[0].record.has_value()) << control.flaws[0].reason;
}

TEST(TrialAccuracy, AFlawWhoseStartPassedTheChalkIsNotChalkedFromMidway) {
  // A 400 mm flaw on face A, then one on face B starting 10 mm after it ends, with strokes
  // allowed that close (marking.stroke_gap_mm): the manipulator lifts from the first and crosses
  // to the other face while the second's start passes the chalk. Begun late by more than
  // max_late_start_mm, the chalk would start mid-flaw: the flaw is left unmarked, with the
  // reason. With a generous limit it is chalked, from midway.
  auto twoFlaws = [](double max_late_mm) {
    app::TrialSpec spec = shortLine("fused", {"marking.max_late_start_mm=" + std::to_string(max_late_mm),
                                              "marking.stroke_gap_mm=0"});
    sim::FlawLine b = spec.flaws[0];
    b.face = sim::BilletFace::kB;
    b.across_m = 0.080;
    b.start_m = spec.flaws[0].start_m + spec.flaws[0].length_m + 0.010;
    b.length_m = 0.40;
    spec.flaws.push_back(b);
    return spec;
  };
  const app::TrialResult strict = calibrateAndRun(twoFlaws(50.0));
  ASSERT_EQ(strict.error, "");
  ASSERT_EQ(strict.flaws.size(), 2u);
  EXPECT_EQ(strict.flaws[0].outcome, "marked");
  EXPECT_EQ(strict.flaws[1].outcome, "unmarked");
  EXPECT_NE(strict.flaws[1].reason.find("start passed the chalk"), std::string::npos) << strict.flaws[1].reason;
  EXPECT_EQ(strict.flaws[1].chalk_points, 0) << "no chalk at all on the flaw left unmarked";

  const app::TrialResult lenient = calibrateAndRun(twoFlaws(1000.0));
  ASSERT_EQ(lenient.error, "");
  ASSERT_EQ(lenient.flaws.size(), 2u);
  EXPECT_EQ(lenient.flaws[1].outcome, "marked") << lenient.flaws[1].reason;
  EXPECT_LT(lenient.flaws[1].deviation.covered_fraction, 1.0) << "chalked from midway";
}

// The chalk lies on the surface from the overdraw before the flaw's detected start to the
// overdraw past its detected end, at any line speed: the pen is commanded ahead by its times to
// the surface and back off it (130 ms of its 150 ms stroke, and 20 ms at the 4 mm press, scaled
// by the compression the holder reads), and at the time due, not at the next tick of the
// controller (5 ms, 10 mm at 2 m/s). What is left is the billet's head seen by the photo-eyes at E1 and
// E2 at a tick each (their difference is within a tick of travel either way). Before, the pen was
// commanded a whole stroke ahead at the first tick past its time, and its chalk touched 20 ms
// early: 4 mm at 0.2 m/s, 40 mm at 2 m/s.
TEST(TrialAccuracy, TheChalkStartsAndEndsTheOverdrawBeyondTheFlawAtAnyLineSpeed) {
  int off_phase = 0;  // trials whose pen down and up fall at different phases of the tick
  for (const double speed : {0.2, 1.0, 2.0}) {
    std::ostringstream set;
    set << "line.speed_m_s=" << speed;
    SCOPED_TRACE(set.str());
    const app::TrialSpec spec = shortLine("fused", {set.str()});
    const app::TrialResult r = calibrateAndRun(spec);
    ASSERT_EQ(r.error, "");
    ASSERT_EQ(r.flaws.size(), 1u);
    const app::FlawResult& f = r.flaws[0];
    ASSERT_TRUE(f.record.has_value());
    EXPECT_EQ(f.outcome.rfind("marked", 0), 0u) << f.reason;
    EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
    // The encoders latch their eyes' edges, and the pen is served at its time: what is left is
    // the twin's 1 ms physics step, twice (the edge and the pen).
    const double tolerance_m = 0.0015 + 2.0 * speed * spec.line.twin.physics.time_step_s;
    EXPECT_NEAR(chalkStartPastDetected(f), -spec.controller.overdraw_m, tolerance_m) << f.record->method;
    EXPECT_NEAR(chalkEndPastDetected(f), spec.controller.overdraw_m, tolerance_m) << f.record->method;
    // Served between the controller's ticks: a pen commanded only at its ticks would go down
    // and up at the same phase of the 5 ms tick (the twin's steps are whole milliseconds).
    const double between_ms = (f.record->t_lift_s - f.record->t_press_s) * 1e3;
    const long tick_ms = std::lround(spec.controller.tick_s * 1e3);
    off_phase += std::lround(between_ms) % tick_ms != 0;
  }
  EXPECT_GT(off_phase, 0);
}

// Where a billet's edges fall between the controller's 5 ms ticks does not move its chalk when
// the encoders latch the eyes' edges: the billet starts a quarter of a tick's travel further
// back each time (2 m/s, 10 mm a tick), over a whole tick. Without the latches each edge is
// placed at the count read at the next tick: the start is off by the difference of the E2 and
// E1 edges' lateness, which changes as one of them crosses a tick within the sweep.
TEST(TrialAccuracy, TheLatchedEdgesKeepTheChalkWhereverTheEdgesFallBetweenTicks) {
  const double speed = 2.0;
  auto starts = [&](bool latch, int phases) {
    // Mode none: at 2 m/s the 3D result comes too late for the chalk (0.7 s of acquisition
    // against 0.9 s of travel) and falls back to its target; where the edges are placed is the
    // same in every mode.
    app::TrialSpec spec = shortLine("none", {"line.speed_m_s=2", std::string("sensors.latch_eyes=") + (latch ? "true" : "false")});
    const double y0 = spec.head_start_y_m;
    std::vector<double> out;
    for (int k = 0; k < phases; ++k) {
      SCOPED_TRACE("latch " + std::to_string(latch) + ", phase " + std::to_string(k));
      spec.head_start_y_m = y0 - k * speed * spec.controller.tick_s / 4;
      const app::TrialResult r = calibrateAndRun(spec);
      EXPECT_EQ(r.error, "");
      if (r.flaws.size() != 1 || !r.flaws[0].record) {
        ADD_FAILURE() << "no flaw recorded";
        continue;
      }
      const app::FlawResult& f = r.flaws[0];
      EXPECT_EQ(f.outcome, "marked") << f.reason;
      const double start_m = chalkStartPastDetected(f) + spec.controller.overdraw_m;
      out.push_back(start_m);
      if (latch) {
        const double tolerance_m = 0.0015 + 2.0 * speed * spec.line.twin.physics.time_step_s;
        EXPECT_NEAR(start_m, 0.0, tolerance_m);
        EXPECT_NEAR(chalkEndPastDetected(f) - spec.controller.overdraw_m, 0.0, tolerance_m);
        EXPECT_TRUE(f.deviation.fully_covered) << f.deviation.covered_fraction;
        EXPECT_TRUE(r.alarms.empty()) << r.alarms.front();
      }
    }
    return out;
  };
  auto spread = [](const std::vector<double>& v) {
    return v.empty() ? 0.0 : *std::max_element(v.begin(), v.end()) - *std::min_element(v.begin(), v.end());
  };
  const std::vector<double> latched = starts(true, 4);
  const std::vector<double> unlatched = starts(false, 4);
  ASSERT_EQ(latched.size(), 4u);
  ASSERT_EQ(unlatched.size(), 4u);
  // Latched, the edges are placed at the twin's 1 ms physics steps: the starts may differ by
  // two steps' travel (the E1 and E2 edges), not by the ticks'.
  const double step_m = speed * app::scenarioTrialSpec(scenarios::loadScenario(
                                    std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {})).line.twin.physics.time_step_s;
  EXPECT_LE(spread(latched), 2.0 * step_m + 1e-4);
  EXPECT_GT(spread(unlatched), spread(latched) + 0.003) << "the phase of the edges moves an unlatched start";
}

// The chalk holder's travel sensor tells the controller whether the chalk drew. The
// manipulator's base is knocked after the calibration: 20 mm up along the tool axis, the chalk
// stops short of the surface (the holder takes up 4 mm of press and travels 15 mm), and the flaw
// is left unmarked with the holder's word, which the twin's own audit of the chalk confirms; 15 mm
// down, the holder bottoms out and the operator is told. Where it is not knocked, every reading
// has the chalk on the surface.
TEST(TrialAccuracy, AChalkThatNeverReachesTheSurfaceLeavesTheFlawUnmarked) {
  const app::TrialSpec spec = shortLine("fused");
  app::CalibrationProcedure one_placement;
  one_placement.placements = 1;
  const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, one_placement);
  ASSERT_EQ(cal.error, "");
  auto knocked = [&](double up_m) {
    app::TrialSpec k = spec;
    k.line.twin.manipulator.T_world_M.translation() -= up_m * (k.line.twin.manipulator.T_world_M.linear() *
                                                               k.line.twin.manipulator.tool_axis_in_m);
    return app::runTrial(k, cal, 1000);
  };

  const app::TrialResult ok = knocked(0.0);
  ASSERT_EQ(ok.error, "");
  ASSERT_EQ(ok.flaws.size(), 1u);
  ASSERT_TRUE(ok.flaws[0].record.has_value());
  const line::FlawRecord& r0 = *ok.flaws[0].record;
  EXPECT_EQ(ok.flaws[0].outcome, "marked") << ok.flaws[0].reason;
  EXPECT_GT(r0.chalk_readings, 100) << "read at every tick over the 400 mm flaw";
  EXPECT_EQ(r0.chalk_touching, r0.chalk_readings);
  // On a quiet line the holder takes up about the press depth (4 mm) all along.
  const double mean_compression_m = r0.chalk_compression_sum_m / r0.chalk_touching;
  EXPECT_NEAR(mean_compression_m, spec.controller.press_depth_m, 0.0015);
  EXPECT_LE(r0.chalk_compression_min_m, mean_compression_m);
  EXPECT_GE(r0.chalk_compression_max_m, mean_compression_m);
  EXPECT_LT(r0.chalk_compression_max_m - r0.chalk_compression_min_m, 0.002);
  EXPECT_EQ(r0.chalk_bottomed, 0);
  EXPECT_EQ(r0.chalk_read_failures, 0);

  const app::TrialResult high = knocked(0.020);
  ASSERT_EQ(high.error, "");
  ASSERT_EQ(high.flaws.size(), 1u);
  const app::FlawResult& f = high.flaws[0];
  ASSERT_TRUE(f.record.has_value());
  EXPECT_EQ(f.outcome, "unmarked");
  EXPECT_NE(f.reason.find("the chalk was on the surface for 0 of"), std::string::npos) << f.reason;
  EXPECT_GT(f.record->chalk_readings, 100);
  EXPECT_EQ(f.chalk_points, 0) << "the twin's audit: no chalk on the billet";
  EXPECT_GT(f.chalk_missed_steps, 0);
  EXPECT_FALSE(f.deviation.fully_covered);
  EXPECT_TRUE(std::any_of(high.alarms.begin(), high.alarms.end(), [](const std::string& a) {
    return a.find("unmarked: the chalk was on the surface") != std::string::npos;
  }));

  const app::TrialResult low = knocked(-0.015);
  ASSERT_EQ(low.error, "");
  ASSERT_EQ(low.flaws.size(), 1u);
  ASSERT_TRUE(low.flaws[0].record.has_value());
  EXPECT_EQ(low.flaws[0].outcome, "marked") << low.flaws[0].reason;
  EXPECT_GT(low.flaws[0].record->chalk_bottomed, 0);
  EXPECT_GT(low.flaws[0].chalk_bottomed_steps, 0) << "the twin's audit agrees";
  EXPECT_TRUE(std::any_of(low.alarms.begin(), low.alarms.end(), [](const std::string& a) {
    return a.find("chalk holder bottomed out") != std::string::npos;
  }));

  // 6 mm further in than planned (10 mm of the holder's 15 mm), the chalk takes longer to come off
  // the surface after pen up: 50 ms, not 20. The lift is led by the compression the holder read,
  // so the line still ends at the overdraw past the flaw, where the lead of the planned press
  // alone would end it 6 mm later.
  const app::TrialResult deep = knocked(-0.006);
  ASSERT_EQ(deep.error, "");
  ASSERT_EQ(deep.flaws.size(), 1u);
  ASSERT_TRUE(deep.flaws[0].record.has_value());
  const app::FlawResult& fd = deep.flaws[0];
  EXPECT_EQ(fd.outcome, "marked") << fd.reason;
  EXPECT_EQ(fd.record->chalk_bottomed, 0);
  EXPECT_NEAR(chalkEndPastDetected(fd), spec.controller.overdraw_m, 0.0025)
      << "compression " << fd.record->chalk_compression_sum_m / std::max(1, fd.record->chalk_touching) * 1e3 << " mm";
}

// A cell without the holder's sensor cannot tell: the knocked manipulator's flaw is reported as
// marked, and its record says that the chalk was not measured. A sensor that sometimes does not
// answer leaves the readings it gave to judge by, and the operator is told.
TEST(TrialAccuracy, WithoutTheChalkHoldersSensorTheStrokeIsNotJudged) {
  app::CalibrationProcedure one_placement;
  one_placement.placements = 1;
  auto run = [&](const std::vector<std::string>& sets, double up_m) {
    app::TrialSpec spec = shortLine("fused", sets);
    const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, one_placement);
    EXPECT_EQ(cal.error, "");
    spec.line.twin.manipulator.T_world_M.translation() -=
        up_m * (spec.line.twin.manipulator.T_world_M.linear() * spec.line.twin.manipulator.tool_axis_in_m);
    return app::runTrial(spec, cal, 1000);
  };
  const app::TrialResult blind = run({"sensors.chalk_sensor=false"}, 0.020);
  ASSERT_EQ(blind.error, "");
  ASSERT_EQ(blind.flaws.size(), 1u);
  ASSERT_TRUE(blind.flaws[0].record.has_value());
  EXPECT_EQ(blind.flaws[0].outcome, "marked");
  EXPECT_EQ(blind.flaws[0].chalk_points, 0) << "the twin knows better";
  EXPECT_EQ(blind.flaws[0].record->chalk_readings, 0);
  EXPECT_EQ(blind.flaws[0].record->chalk_note, "not measured: the manipulator has no chalk holder travel sensor");

  // Without the holder's readings the lift is not led (the compression it would be scaled by is
  // not known): the chalk leaves the surface past the overdraw by the press's take-up, 20 ms or
  // 4 mm at 0.2 m/s, never before it.
  const app::TrialResult blind_on = run({"sensors.chalk_sensor=false"}, 0.0);
  ASSERT_EQ(blind_on.error, "");
  ASSERT_EQ(blind_on.flaws.size(), 1u);
  ASSERT_TRUE(blind_on.flaws[0].record.has_value());
  const app::FlawResult& b = blind_on.flaws[0];
  EXPECT_NEAR(chalkEndPastDetected(b), 0.005 + 0.004, 0.0015);
  EXPECT_TRUE(b.deviation.fully_covered);

  const app::TrialResult flaky = run({"sensors.chalk_sensor_fail_probability=0.3"}, 0.0);
  ASSERT_EQ(flaky.error, "");
  ASSERT_EQ(flaky.flaws.size(), 1u);
  ASSERT_TRUE(flaky.flaws[0].record.has_value());
  const line::FlawRecord& r = *flaky.flaws[0].record;
  EXPECT_EQ(flaky.flaws[0].outcome, "marked") << flaky.flaws[0].reason;
  EXPECT_GT(r.chalk_read_failures, 0);
  EXPECT_GT(r.chalk_readings, r.chalk_read_failures) << "about 30% fail";
  EXPECT_EQ(r.chalk_touching, r.chalk_readings);
  EXPECT_NE(r.chalk_note.find("timeout (chalk holder sensor: no answer)"), std::string::npos) << r.chalk_note;
  EXPECT_TRUE(std::any_of(flaky.alarms.begin(), flaky.alarms.end(), [](const std::string& a) {
    return a.find("the chalk holder could not be read") != std::string::npos;
  }));
}

TEST(TrialSpecFromScenario, MarkingAndRefreshKeysReachTheController) {
  const std::string nominal = std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml";
  const app::TrialSpec defaults = app::scenarioTrialSpec(scenarios::loadScenario(nominal));
  // Unset, the controller keeps its own defaults and the pen lead is the pen's own time.
  const line::ControllerConfig base;
  EXPECT_DOUBLE_EQ(defaults.controller.overdraw_m, base.overdraw_m);
  EXPECT_DOUBLE_EQ(defaults.controller.chalk_contact_min_m, base.chalk_contact_min_m);
  EXPECT_DOUBLE_EQ(defaults.controller.chalk_min_contact_fraction, base.chalk_min_contact_fraction);
  EXPECT_DOUBLE_EQ(defaults.controller.refresh_lead_s, base.refresh_lead_s);
  EXPECT_DOUBLE_EQ(defaults.controller.refresh_crop_half_m, base.refresh_crop_half_m);
  EXPECT_EQ(defaults.controller.refresh_pixel_step, base.refresh_pixel_step);
  EXPECT_DOUBLE_EQ(defaults.controller.refresh_latency_quantum_s, base.refresh_latency_quantum_s);
  EXPECT_EQ(defaults.controller.line_samples, base.line_samples);
  EXPECT_DOUBLE_EQ(defaults.controller.detection.edge_search_mm, base.detection.edge_search_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.detection.edge_pair_tolerance_mm, base.detection.edge_pair_tolerance_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.detection.edge_step_balance, base.detection.edge_step_balance);
  // The twin pen's time to the surface and back off it: 26 and 4 of its 30 mm at the 4 mm press.
  const sim::ManipulatorConfig& pen = defaults.line.twin.manipulator;
  EXPECT_NEAR(defaults.controller.pen_lead_s, pen.pen_time_s * (pen.pen_lift_m - 0.004) / pen.pen_lift_m, 1e-12);
  EXPECT_NEAR(defaults.controller.lift_lead_s, pen.pen_time_s * 0.004 / pen.pen_lift_m, 1e-12);
  EXPECT_NEAR(defaults.controller.pen_lead_s, 0.130, 1e-9);
  EXPECT_NEAR(defaults.controller.lift_lead_s, 0.020, 1e-9);
  EXPECT_DOUBLE_EQ(defaults.controller.tail_frames_grace_s, base.tail_frames_grace_s);
  EXPECT_DOUBLE_EQ(defaults.controller.coverage_tolerance_mm, base.coverage_tolerance_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.e1_standstill_s, base.e1_standstill_s);
  EXPECT_TRUE(defaults.line.trigger_from_head);
  EXPECT_TRUE(defaults.line.e1_at_detection_eye);
  EXPECT_TRUE(defaults.line.latch_eyes);
  EXPECT_DOUBLE_EQ(defaults.controller.latch_retry_s, base.latch_retry_s);
  EXPECT_DOUBLE_EQ(defaults.controller.busy_capture_max_m, base.busy_capture_max_m);
  EXPECT_DOUBLE_EQ(defaults.controller.fallback_margin_m, base.fallback_margin_m);
  EXPECT_DOUBLE_EQ(defaults.line.camera3d_exposure_delay_s, 0.0);
  EXPECT_TRUE(defaults.line.camera3d_stamps_exposure);
  EXPECT_FALSE(defaults.controller.e1_scale_from_e2);
  EXPECT_DOUBLE_EQ(defaults.controller.e1_scale_min_travel_m, base.e1_scale_min_travel_m);
  EXPECT_DOUBLE_EQ(defaults.controller.e1_scale_max_deviation, base.e1_scale_max_deviation);
  EXPECT_DOUBLE_EQ(pen.chalk_width_m, sim::ManipulatorConfig{}.chalk_width_m);

  const app::TrialSpec set = app::scenarioTrialSpec(scenarios::loadScenario(
      nominal, {"marking.overdraw_mm=8", "marking.pen_lead_ms=220", "marking.lift_lead_ms=35", "marking.move_speed_m_s=0.6",
                "marking.press_depth_mm=3", "marking.chalk_contact_min_mm=1.5", "marking.chalk_min_contact_fraction=0.6",
                "marking.max_late_start_mm=20", "sensors.acquisition_timeout_ms=1500", "sensors.latch_retry_s=7",
                "sensors.busy_camera_max_mm=30", "marking.fallback_margin_mm=80", "sensors.camera3d_exposure_delay_ms=12", "sensors.camera3d_stamps_exposure=false", "relocalization.line_frames=5",
                "refresh.lead_s=3", "refresh.min_s=1.5", "refresh.guard_s=0.5", "refresh.max_shift_mm=6",
                "refresh.crop_half_mm=200", "refresh.pixel_step=3", "refresh.quantum_ms=50", "detection.edge_search_mm=30", "detection.edge_pair_tolerance_mm=2",
                "detection.edge_step_balance=0.7",
                "detection.tail_frames_grace_ms=400", "detection.coverage_tolerance_mm=5", "detection.e1_standstill_ms=20",
                "sensors.trigger_from_head=false", "sensors.e1_at_detection_eye=false",
                "sensors.latch_eyes=false", "line.e1_scale_from_e2=true", "line.e1_scale_min_travel_m=1.5",
                "line.e1_scale_max_deviation=0.02", "marking.chalk_width_mm=6"}));
  EXPECT_DOUBLE_EQ(set.controller.overdraw_m, 0.008);
  EXPECT_DOUBLE_EQ(set.controller.pen_lead_s, 0.22);
  EXPECT_DOUBLE_EQ(set.controller.lift_lead_s, 0.035);
  EXPECT_DOUBLE_EQ(set.controller.move_speed_m_s, 0.6);
  EXPECT_DOUBLE_EQ(set.controller.press_depth_m, 0.003);
  EXPECT_DOUBLE_EQ(set.line.twin.manipulator.chalk_width_m, 0.006);
  EXPECT_DOUBLE_EQ(set.controller.chalk_contact_min_m, 0.0015);
  EXPECT_DOUBLE_EQ(set.controller.chalk_min_contact_fraction, 0.6);
  EXPECT_DOUBLE_EQ(set.controller.max_late_start_m, 0.02);
  EXPECT_DOUBLE_EQ(set.controller.acquisition_timeout_s, 1.5);
  EXPECT_DOUBLE_EQ(set.controller.latch_retry_s, 7.0);
  EXPECT_DOUBLE_EQ(set.controller.busy_capture_max_m, 0.03);
  EXPECT_DOUBLE_EQ(set.controller.fallback_margin_m, 0.08);
  EXPECT_DOUBLE_EQ(set.line.camera3d_exposure_delay_s, 0.012);
  EXPECT_FALSE(set.line.camera3d_stamps_exposure);
  EXPECT_EQ(set.controller.line_samples, 5);
  EXPECT_DOUBLE_EQ(set.controller.refresh_lead_s, 3.0);
  EXPECT_DOUBLE_EQ(set.controller.refresh_min_s, 1.5);
  EXPECT_DOUBLE_EQ(set.controller.refresh_guard_s, 0.5);
  EXPECT_DOUBLE_EQ(set.controller.refresh_max_shift_m, 0.006);
  EXPECT_DOUBLE_EQ(set.controller.refresh_crop_half_m, 0.2);
  EXPECT_EQ(set.controller.refresh_pixel_step, 3);
  EXPECT_DOUBLE_EQ(set.controller.refresh_latency_quantum_s, 0.05);
  EXPECT_DOUBLE_EQ(set.controller.detection.edge_search_mm, 30.0);
  EXPECT_DOUBLE_EQ(set.controller.detection.edge_pair_tolerance_mm, 2.0);
  EXPECT_DOUBLE_EQ(set.controller.detection.edge_step_balance, 0.7);
  EXPECT_DOUBLE_EQ(set.controller.tail_frames_grace_s, 0.4);
  EXPECT_DOUBLE_EQ(set.controller.coverage_tolerance_mm, 5.0);
  EXPECT_DOUBLE_EQ(set.controller.e1_standstill_s, 0.02);
  EXPECT_FALSE(set.line.trigger_from_head);
  EXPECT_FALSE(set.line.e1_at_detection_eye);
  EXPECT_FALSE(set.line.latch_eyes);
  EXPECT_TRUE(set.controller.e1_scale_from_e2);
  EXPECT_DOUBLE_EQ(set.controller.e1_scale_min_travel_m, 1.5);
  EXPECT_DOUBLE_EQ(set.controller.e1_scale_max_deviation, 0.02);
  EXPECT_EQ(set.controller.validate(), "");
}

TEST(TrialSpecFromScenario, DescriptorAndFusionKeysReachBothEndsOfTheMatch) {
  const std::string nominal = std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml";
  const app::TrialSpec defaults = app::scenarioTrialSpec(scenarios::loadScenario(nominal));
  // Unset, the pipeline's own defaults hold.
  const pipeline::DescriptorConfig d0;
  EXPECT_DOUBLE_EQ(defaults.controller.descriptor.h1, d0.h1);
  EXPECT_EQ(defaults.controller.descriptor.grid, d0.grid);
  EXPECT_EQ(defaults.controller.descriptor.harmonic_m, d0.harmonic_m);
  EXPECT_DOUBLE_EQ(defaults.controller.descriptor.cell_mm, d0.cell_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.descriptor.smooth_mm, d0.smooth_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.descriptor.search_half_across_mm, d0.search_half_across_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.descriptor.search_half_along_mm, d0.search_half_along_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.descriptor.flaw_mask_half_width_mm, d0.flaw_mask_half_width_mm);
  EXPECT_EQ(defaults.controller.descriptor.refine_grid, d0.refine_grid);
  EXPECT_DOUBLE_EQ(defaults.controller.descriptor.refine_half_mm, d0.refine_half_mm);
  EXPECT_DOUBLE_EQ(defaults.controller.fusion.h2_m, pipeline::FusionConfig{}.h2_m);
  EXPECT_FALSE(defaults.controller.fusion.along_from_descriptor);

  const app::TrialSpec set = app::scenarioTrialSpec(scenarios::loadScenario(
      nominal, {"descriptor.h1=0.35", "descriptor.grid=6", "descriptor.harmonic_m=1", "descriptor.cell_mm=2",
                "descriptor.smooth_mm=1", "descriptor.search_half_mm=5", "descriptor.mask_half_width_mm=3",
                "descriptor.refine_grid=5", "descriptor.refine_half_mm=0.8", "fusion.h2_mm=2.5"}));
  // D_2d (the detector) and D_3d (the controller) must be computed alike, or Eq. 3 compares
  // unlike things.
  for (const pipeline::DescriptorConfig* d : {&set.controller.descriptor, &set.controller.detection.descriptor}) {
    EXPECT_DOUBLE_EQ(d->h1, 0.35);
    EXPECT_EQ(d->grid, 6);
    EXPECT_EQ(d->harmonic_m, 1);
    EXPECT_DOUBLE_EQ(d->cell_mm, 2.0);
    EXPECT_DOUBLE_EQ(d->smooth_mm, 1.0);
    EXPECT_DOUBLE_EQ(d->search_half_across_mm, 5.0);
    EXPECT_DOUBLE_EQ(d->search_half_along_mm, 5.0);
    EXPECT_DOUBLE_EQ(d->flaw_mask_half_width_mm, 3.0);
    EXPECT_EQ(d->refine_grid, 5);
    EXPECT_DOUBLE_EQ(d->refine_half_mm, 0.8);
  }
  EXPECT_DOUBLE_EQ(set.controller.fusion.h2_m, 0.0025);
  EXPECT_EQ(set.controller.validate(), "");

  // The window along the billet on its own, and Eq. 6 across the billet only.
  const app::TrialSpec along = app::scenarioTrialSpec(scenarios::loadScenario(
      nominal, {"descriptor.search_half_mm=5", "descriptor.search_half_along_mm=40", "fusion.along_from_descriptor=true"}));
  for (const pipeline::DescriptorConfig* d : {&along.controller.descriptor, &along.controller.detection.descriptor}) {
    EXPECT_DOUBLE_EQ(d->search_half_across_mm, 5.0);
    EXPECT_DOUBLE_EQ(d->search_half_along_mm, 40.0);
  }
  EXPECT_TRUE(along.controller.fusion.along_from_descriptor);

  for (const std::string bad : {"descriptor.h1=0", "descriptor.grid=0", "descriptor.cell_mm=0.5",
                                "descriptor.refine_grid=-1", "descriptor.refine_half_mm=-1", "fusion.h2_mm=0",
                                "descriptor.search_half_along_mm=-1", "descriptor.search_half_along_mm=51",
                                "descriptor.search_half_along_mm=0.3",
                                "fusion.along_from_descriptor=3"}) {
    try {
      scenarios::loadScenario(nominal, {bad});
      ADD_FAILURE() << bad << " was accepted";
    } catch (const scenarios::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(bad.substr(0, bad.find('='))), std::string::npos) << e.what();
    }
  }
}

TEST(TrialSpecFromScenario, TheWheelsSlipReachesEachEncoder) {
  const app::TrialSpec spec = app::scenarioTrialSpec(scenarios::loadScenario(
      std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml",
      {"sensors.e1_slip_fraction=0.002", "sensors.e1_slip_sigma=0.001", "sensors.e2_slip_fraction=0.003",
       "sensors.e2_slip_sigma=0.0005", "sensors.encoder_slip_correlation_m=2"}));
  ASSERT_EQ(spec.line.twin.encoders.size(), 2u);
  const sim::EncoderConfig& e1 = spec.line.twin.encoders[0];
  const sim::EncoderConfig& e2 = spec.line.twin.encoders[1];
  EXPECT_EQ(e1.name, "E1");
  EXPECT_EQ(e2.name, "E2");
  EXPECT_DOUBLE_EQ(e1.slip_fraction, 0.002);
  EXPECT_DOUBLE_EQ(e1.slip_sigma, 0.001);
  EXPECT_DOUBLE_EQ(e2.slip_fraction, 0.003);
  EXPECT_DOUBLE_EQ(e2.slip_sigma, 0.0005);
  EXPECT_DOUBLE_EQ(e1.slip_correlation_length_m, 2.0);
  EXPECT_DOUBLE_EQ(e2.slip_correlation_length_m, 2.0);
  // By default neither wheel slips.
  const app::TrialSpec nominal =
      app::scenarioTrialSpec(scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml"));
  for (const sim::EncoderConfig& e : nominal.line.twin.encoders) {
    EXPECT_EQ(e.slip_fraction, 0.0) << e.name;
    EXPECT_EQ(e.slip_sigma, 0.0) << e.name;
  }
}

TEST(TrialSpecFromScenario, AFixedInstallationIsTheScenarioSeedsRollerTable) {
  const std::string nominal = std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml";
  const app::TrialSpec own = app::scenarioTrialSpec(scenarios::loadScenario(nominal));
  EXPECT_FALSE(own.line.twin.perturbations.installation_seed.has_value());
  const app::TrialSpec site = app::scenarioTrialSpec(
      scenarios::loadScenario(nominal, {"perturbations.fixed_installation=true", "seed=9"}));
  ASSERT_TRUE(site.line.twin.perturbations.installation_seed.has_value());
  EXPECT_EQ(*site.line.twin.perturbations.installation_seed, 9u);
}

// flaws.at_ends: a flaw at each end needs room for two of the longest flaws and their clearance
// between the margins; the scenario's own check (the longest flaw between the margins) is weaker.
TEST(TrialSpecFromScenario, FlawsAtTheEndsThatCannotBothFitAreRefused) {
  const std::string nominal = std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml";
  const std::vector<std::string> ends = {"billet.length_m=6", "flaws.per_billet=2", "flaws.at_ends=true",
                                         "flaws.head_margin_mm=5", "flaws.tail_margin_mm=5"};
  EXPECT_EQ(app::scenarioTrialSpec(scenarios::loadScenario(nominal, ends)).validate(), "");
  std::vector<std::string> too_long = ends;  // 1.5 + 1.5 m margins, two flaws up to 1.5 m: 6.35 m
  for (const char* k : {"flaws.head_margin_mm=1500", "flaws.tail_margin_mm=1500", "flaws.min_length_mm=1000",
                        "flaws.max_length_mm=1500"})
    too_long.push_back(k);
  const std::string e = app::scenarioTrialSpec(scenarios::loadScenario(nominal, too_long)).validate();
  EXPECT_NE(e.find("flaws.at_ends"), std::string::npos) << e;
  // One flaw asked for: the tail's place is not needed.
  too_long.push_back("flaws.per_billet=1");
  EXPECT_EQ(app::scenarioTrialSpec(scenarios::loadScenario(nominal, too_long)).validate(), "");
}

TEST(TrialSpecFromScenario, ImpossibleMarkingAndRefreshValuesAreRefusedByName) {
  const std::string nominal = std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml";
  auto refused = [&](const std::string& set, const std::string& named) {
    try {
      scenarios::loadScenario(nominal, {set});
    } catch (const scenarios::ConfigError& e) {
      EXPECT_NE(std::string(e.what()).find(named), std::string::npos) << e.what();
      return;
    }
    ADD_FAILURE() << set << " was accepted";
  };
  refused("marking.overdraw_mm=-1", "marking.overdraw_mm");
  refused("marking.move_speed_m_s=0", "marking.move_speed_m_s");
  refused("marking.chalk_min_contact_fraction=1.5", "marking.chalk_min_contact_fraction");
  refused("marking.chalk_contact_min_mm=-1", "marking.chalk_contact_min_mm");
  refused("relocalization.line_frames=1", "relocalization.line_frames");
  refused("refresh.min_s=4", "refresh.min_s must be < refresh.lead_s");
  // Equal is refused by the scenario's names too (the controller needs lead > min).
  refused("refresh.min_s=2.5", "refresh.min_s must be < refresh.lead_s");
  refused("refresh.crop_half_mm=abc", "refresh.crop_half_mm");
  refused("refresh.pixel_step=0", "refresh.pixel_step");
}

// The twin renders with its thread's renderer (one OpenGL context and one set of compiled
// programs for every trial on the thread). Nothing of one trial may reach the next through it:
// the same trial on a thread that has just rendered another gives the same result, to the bit,
// as on a thread of its own.
TEST(TrialDeterminism, ATrialAfterAnotherOnTheSameThreadIsTheSameAsAlone) {
  const app::TrialSpec spec = shortLine("fused");
  app::TrialResult alone, after;
  std::thread([&] { alone = calibrateAndRun(spec, 1000); }).join();
  std::thread([&] {
    const app::TrialResult other = calibrateAndRun(shortLine("fused", {"billet.length_m=7"}), 1001);
    ASSERT_EQ(other.error, "");
    after = calibrateAndRun(spec, 1000);
  }).join();
  ASSERT_EQ(alone.error, "");
  ASSERT_EQ(after.error, "");
  ASSERT_EQ(alone.flaws.size(), after.flaws.size());
  ASSERT_EQ(alone.flaws.size(), 1u);
  for (std::size_t i = 0; i < alone.flaws.size(); ++i) {
    const app::FlawResult& a = alone.flaws[i];
    const app::FlawResult& b = after.flaws[i];
    ASSERT_TRUE(a.record.has_value()) << "not detected";
    ASSERT_TRUE(b.record.has_value()) << "not detected after the other trial";
    EXPECT_EQ(a.outcome, b.outcome);
    EXPECT_EQ(a.record->detection.x2d_mm, b.record->detection.x2d_mm);
    EXPECT_EQ(a.record->detection.start_mm, b.record->detection.start_mm);
    EXPECT_EQ(a.record->detection.width_mm, b.record->detection.width_mm);
    ASSERT_TRUE(a.record->p_cam.has_value());
    ASSERT_TRUE(b.record->p_cam.has_value());
    EXPECT_EQ(*a.record->p_cam, *b.record->p_cam);
    EXPECT_EQ(a.record->descriptor_distance, b.record->descriptor_distance);
    EXPECT_EQ(a.deviation.mean_abs_dev_m, b.deviation.mean_abs_dev_m);
    EXPECT_EQ(a.deviation.max_abs_dev_m, b.deviation.max_abs_dev_m);
    EXPECT_EQ(a.deviation.samples_with_chalk, b.deviation.samples_with_chalk);
  }
  EXPECT_EQ(alone.false_detections.size(), after.false_detections.size());
  EXPECT_EQ(alone.strokes.size(), after.strokes.size());
}

// The calibration's dots are found in the 3D frame by the depth around them. A speckle outlier
// or a flying pixel in that window once tilted the fitted plane past its flatness check and lost
// the dot: with the nominal line's seed 3, 3 of 8 dots were lost.
namespace {
/// The calibration in the twin of the nominal line's seed 3, the billet at one placement.
app::CalibrationOutcome calibrateSeed3(app::CalibrationProcedure proc, app::TrialSpec* spec_out = nullptr) {
  const scenarios::Scenario sc = scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {"seed=3"});
  const app::TrialSpec spec = app::scenarioTrialSpec(sc);
  if (spec_out) *spec_out = spec;
  proc.placements = 1;
  return app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 3, proc);
}
}  // namespace

TEST(TrialCalibration, EveryDotIsFoundThoughItsDepthWindowHoldsOutliers) {
  const app::CalibrationOutcome cal = calibrateSeed3({});
  ASSERT_EQ(cal.error, "");
  EXPECT_EQ(cal.points, 8);
  EXPECT_EQ(cal.flagged, 0);
  EXPECT_LT(cal.rms_mm, 0.5);
}

// The static 2D calibration's dots lie along the resting billet, up to 210 mm either side of the
// chalk's plane. Fitted as they lie, that spread went into the x_2d line: a flaw's chalk started
// up to 60 mm early or late with where it lay across its face. Slid onto the plane first, every
// static target lies on it, and the line moves 1 mm in M per mm of x_2d, as a rigid face does.
TEST(TrialCalibration, TheStaticCalibrationsTargetsLieOnTheChalksPlane) {
  const app::CalibrationOutcome cal = calibrateSeed3({});
  ASSERT_EQ(cal.error, "");
  const Eigen::Vector3d u = cal.cam3d_to_manip.R.col(1);
  const Eigen::Vector3d t = cal.cam3d_to_manip.t;
  double farthest_mark_m = 0.0;
  for (const auto& p : cal.mt_pairs) farthest_mark_m = std::max(farthest_mark_m, std::abs((p.p_manip_m - t).dot(u)));
  EXPECT_GT(farthest_mark_m, 0.1);  // the case: marks far from the plane
  for (const line::StaticFaceCalibration* f : {&cal.static_a, &cal.static_b}) {
    EXPECT_NEAR(f->direction.norm(), 1.0, 0.01);
    for (double x : {0.0, 0.07, 0.14}) EXPECT_LT(std::abs((f->origin_m + x * f->direction - t).dot(u)), 1e-4) << x;
  }
  // Fitted as they lay, the residuals were up to 197 mm (the spread along the billet).
  EXPECT_LT(cal.static_rms_a_mm, 0.6);
  EXPECT_LT(cal.static_rms_b_mm, 0.6);

  // Marks read off the image by hand: the static lines move, the 3D calibration does not.
  app::CalibrationProcedure by_hand;
  by_hand.static_picking_error_m = 0.002;
  const app::CalibrationOutcome h = calibrateSeed3(by_hand);
  ASSERT_EQ(h.error, "");
  EXPECT_EQ(h.cam3d_to_manip.R, cal.cam3d_to_manip.R);
  EXPECT_EQ(h.cam3d_to_manip.t, cal.cam3d_to_manip.t);
  EXPECT_GT((h.static_a.origin_m - cal.static_a.origin_m).norm() + (h.static_b.origin_m - cal.static_b.origin_m).norm(), 1e-4);
  EXPECT_GT(h.static_rms_a_mm + h.static_rms_b_mm, cal.static_rms_a_mm + cal.static_rms_b_mm);
  by_hand.static_picking_error_m = -1.0;
  EXPECT_NE(by_hand.validate().find("calibration.static_picking_error_mm"), std::string::npos);
}

namespace {
/// How far the calibration's T_M_C3 puts a point on the billet's ridge under the 3D camera from
/// where the twin's true poses put it, mm (audit).
double errorAtTheRidgeMm(const app::TrialSpec& spec, const app::CalibrationOutcome& cal) {
  const auto& line = spec.line;
  Eigen::Isometry3d shift = Eigen::Isometry3d::Identity();
  shift.translation() = Eigen::Vector3d(0, spec.controller.chalk_offset_m, 0);
  const Eigen::Isometry3d T_true = line.twin.manipulator.T_world_M.inverse() * shift * line.camera3d.T_world_camera;
  // The ridge of a 140 mm billet seated in a 90 degree groove: about 0.19 m above the apex.
  const Eigen::Vector3d ridge_w(0.0, line.twin.line.camera3d_y_m, line.twin.line.pass_line_z_m + 0.19);
  const Eigen::Vector3d q = line.camera3d.T_world_camera.inverse() * ridge_w;
  return ((cal.cam3d_to_manip.R * q + cal.cam3d_to_manip.t) - T_true * q).norm() * 1e3;
}
}  // namespace

// A resting billet sits as the rollers under it put it. With the rollers 3 mm out of line
// (`lateral_drift`, seed 2) that pose differs between the chalk and the 3D camera by millimetres,
// and the calibration of one placement carries it into every flaw. Placements along the line,
// so that the dots lie all along the billet and at every phase of the roller pitch, average it
// out, as a running billet's flaws do.
TEST(TrialCalibrationAccuracy, PlacementsAlongTheLineAverageOutTheRestingPose) {
  const scenarios::Scenario sc =
      scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/lateral_drift.yaml", {"seed=2"});
  const app::TrialSpec spec = app::scenarioTrialSpec(sc);
  app::CalibrationProcedure one = app::scenarioCalibration(sc);
  one.placements = 1;
  const app::CalibrationProcedure spread = app::scenarioCalibration(sc);
  ASSERT_GT(spread.placements, 1);
  const app::CalibrationOutcome a = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 2, one);
  const app::CalibrationOutcome b = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 2, spread);
  ASSERT_EQ(a.error, "");
  ASSERT_EQ(b.error, "");
  EXPECT_EQ(a.placements, 1);
  EXPECT_EQ(b.placements, spread.placements);
  EXPECT_EQ(b.points, spread.placements * spread.points);
  const double err_one = errorAtTheRidgeMm(spec, a), err_spread = errorAtTheRidgeMm(spec, b);
  EXPECT_GT(err_one, 2.0);
  EXPECT_LT(err_spread, 0.25 * err_one);
}

// A twisted billet (0.75 deg/m, otherwise a quiet line) with the pose refresh: the refresh frame
// sees a section about 1.3 m behind the flaw's, turned against it by the twist. Turned back by
// the twist each frame measures, the refresh takes out the motion until its frame (the budget's
// transport + refresh); taken as the flaw's own section, it leaves a bias of about a millimetre.
// The flaw is short: along a long one the sections turn under a chalk held at one target (0.3
// deg over 0.4 m), which is the budget's transport too.
TEST(TrialRefresh, TheRefreshFrameIsTurnedByTheTwistOnToTheFlawsSection) {
  auto run = [](bool twist) {
    app::TrialSpec spec = shortLine("fused", {"billet.twist_deg_per_m=0.75", "line.pose_refresh=true",
                                              std::string("refresh.twist=") + (twist ? "true" : "false")});
    spec.flaws[0].start_m = 2.0;
    spec.flaws[0].length_m = 0.15;
    return calibrateAndRun(spec);
  };
  const app::TrialResult on = run(true), off = run(false);
  ASSERT_EQ(on.error, "");
  ASSERT_EQ(off.error, "");
  ASSERT_EQ(on.flaws.size(), 1u);
  ASSERT_EQ(off.flaws.size(), 1u);
  for (const app::TrialResult* r : {&on, &off}) {
    const app::FlawResult& f = r->flaws[0];
    ASSERT_TRUE(f.record.has_value()) << "not detected";
    ASSERT_TRUE(f.record->refresh_shift_cam.has_value()) << f.record->refresh_note;
    ASSERT_TRUE(f.budget.has_value());
  }
  ASSERT_TRUE(on.flaws[0].record->refresh_turn_deg.has_value());
  EXPECT_FALSE(off.flaws[0].record->refresh_turn_deg.has_value());
  // 0.75 deg/m over the travel between the two frames (the chalk offset less the refresh's lead).
  EXPECT_NEAR(std::abs(*on.flaws[0].record->refresh_turn_deg), 0.75 * 1.3, 0.2);
  const app::DeviationBudget& a = *on.flaws[0].budget;
  const app::DeviationBudget& b = *off.flaws[0].budget;
  std::printf("  until the refresh frame, less the refresh: %+.3f mm turned, %+.3f mm not; after it %+.3f mm\n",
              a.transport_mm + a.refresh_mm, b.transport_mm + b.refresh_mm, a.after_refresh_mm);
  EXPECT_LT(std::abs(a.transport_mm + a.refresh_mm), 0.3);
  EXPECT_GT(std::abs(b.transport_mm + b.refresh_mm), 0.6);
  // The motion after the refresh frame is the same billet's either way.
  EXPECT_NEAR(a.after_refresh_mm, b.after_refresh_mm, 0.05);
}

// Tracking (refresh.track): refresh frames one after another until the stroke ends. The arm
// is sent to each refreshed target, with the pen down too, and a frame of the billet moves
// every flaw of it that waits for the chalk. On a quiet line with a twisted billet the marks
// stay where one refresh puts them.
TEST(TrialRefresh, TrackingSendsTheArmRefreshedTargetsUntilTheStrokeEnds) {
  auto run = [](bool track) {
    app::TrialSpec spec = shortLine("fused", {"billet.twist_deg_per_m=0.75", "line.pose_refresh=true",
                                              std::string("refresh.track=") + (track ? "true" : "false")});
    spec.flaws[0].start_m = 1.5;
    sim::FlawLine second = spec.flaws[0];
    second.face = sim::BilletFace::kB;
    second.across_m = 0.080;
    second.start_m = 2.6;
    second.length_m = 0.3;
    spec.flaws.push_back(second);
    return calibrateAndRun(spec);
  };
  const app::TrialResult on = run(true), off = run(false);
  ASSERT_EQ(on.error, "");
  ASSERT_EQ(off.error, "");
  ASSERT_EQ(on.flaws.size(), 2u);
  ASSERT_EQ(off.flaws.size(), 2u);
  for (int k = 0; k < 2; ++k) {
    const app::FlawResult& t = on.flaws[k];
    const app::FlawResult& o = off.flaws[k];
    ASSERT_TRUE(t.record.has_value() && o.record.has_value()) << "flaw " << k << " not detected";
    EXPECT_EQ(t.outcome, "marked");
    EXPECT_TRUE(t.deviation.fully_covered) << "flaw " << k;
    EXPECT_EQ(o.record->refreshes, 1) << o.record->refresh_note;
    ASSERT_GE(t.record->refreshes, 3) << t.record->refresh_note;
    // Sent: the hover target, then refreshed ones, each from a later frame; some while the pen
    // is down.
    const auto& sent = t.record->commanded;
    ASSERT_GE(sent.size(), 3u);
    int during_stroke = 0;
    for (size_t i = 1; i < sent.size(); ++i) {
      ASSERT_TRUE(sent[i].frame_s.has_value());
      if (sent[i - 1].frame_s) {
        EXPECT_GT(*sent[i].frame_s, *sent[i - 1].frame_s);
      }
      EXPECT_GT(sent[i].t_s, sent[i - 1].t_s);
      if (sent[i].t_s > t.record->t_press_s && sent[i].t_s < t.record->t_lift_s) ++during_stroke;
    }
    EXPECT_GE(during_stroke, 1) << "flaw " << k << ": no target sent with the pen down";
    EXPECT_LE(*sent.back().frame_s, t.record->t_lift_s);
    // The chalk does what it is sent to do (no smear from the moves with the pen down), and the
    // mark is as good as one refresh's.
    ASSERT_TRUE(t.budget.has_value() && o.budget.has_value());
    EXPECT_LT(std::abs(t.budget->chalk_mm), 0.3) << "flaw " << k;
    EXPECT_LT(t.deviation.mean_abs_dev_m, o.deviation.mean_abs_dev_m + 0.2e-3) << "flaw " << k;
    EXPECT_LT(t.deviation.mean_abs_dev_m, 0.6e-3) << "flaw " << k;
  }
}

// The latency model charges a refresh frame's fit its CPU time rounded up to the refresh's own
// quantum (refresh.quantum_ms), not to the relocalization's 250 ms: a refreshed target is sent
// the acquisition plus a whole number of quanta after its frame was triggered.
TEST(TrialRefresh, ARefreshFitIsChargedInQuantaOfItsOwn) {
  auto firstDelay = [](double quantum_ms) {
    app::TrialSpec spec = shortLine("fused", {"billet.twist_deg_per_m=0.75", "line.pose_refresh=true", "refresh.track=true",
                                              "refresh.quantum_ms=" + std::to_string(quantum_ms)});
    EXPECT_DOUBLE_EQ(spec.controller.latency_quantum_s, 0.25) << "the relocalization's quantum is another";
    const app::TrialResult r = calibrateAndRun(spec);
    EXPECT_EQ(r.error, "");
    double least = 1e9;
    int refreshed = 0;
    for (const app::FlawResult& f : r.flaws) {
      if (!f.record) continue;
      for (const auto& c : f.record->commanded) {
        if (!c.frame_s) continue;
        ++refreshed;
        least = std::min(least, c.t_s - *c.frame_s);
      }
    }
    EXPECT_GE(refreshed, 2);
    // Beyond the acquisition: whole quanta, to within the loop's tick and the frame's fetch.
    const double q = quantum_ms * 1e-3, tick = spec.controller.tick_s;
    const double quanta = (least - spec.line.acquisition_s) / q;
    EXPECT_GE(quanta, 1.0 - 1e-9) << least;
    EXPECT_NEAR(quanta, std::round(quanta), 2 * tick / q) << least;
    return least;
  };
  const double fine = firstDelay(100.0), coarse = firstDelay(250.0);
  // A finer quantum makes the refreshed target sooner when the fit takes less than one of it
  // (9.5 ms on the release build). The fit's time is the CPU's: under the sanitizers, with
  // another test beside it, it can take over 100 ms, and 2 quanta of 100 ms are later than one
  // of 250 ms.
  const double acquisition_s = shortLine("fused").line.acquisition_s;
  if (std::lround((fine - acquisition_s) / 0.1) == 1) {
    EXPECT_LT(fine, coarse) << "a finer quantum makes the refreshed target sooner";
  } else {
    std::printf("the refresh's fit took over 100 ms of CPU here (%.3f s after its frame): not compared\n", fine);
  }
}

// A twisted billet's sections lie rolled at the detection station, so each face is tilted
// against its camera and nearer or farther than calibrated. x_2d read through the section's pose
// (from both faces' corner glow in the trigger that saw the start) lands on the flaw; the linear
// mapping alone (what the correction took out) is off by up to a millimetre.
TEST(TrialPerspective, X2dOfARolledFaceIsReadThroughTheSectionsPose) {
  app::TrialSpec spec = shortLine("fused", {"billet.twist_deg_per_m=1.0"});
  spec.flaws.clear();
  const struct { sim::BilletFace face; double across_mm, start_m; } placed[] = {
      {sim::BilletFace::kA, 40.0, 0.4}, {sim::BilletFace::kB, 100.0, 0.45},
      {sim::BilletFace::kA, 100.0, 5.3}, {sim::BilletFace::kB, 40.0, 5.35}};
  for (const auto& p : placed) {
    sim::FlawLine f;
    f.face = p.face;
    f.across_m = p.across_mm * 1e-3;
    f.start_m = p.start_m;
    f.length_m = 0.12;
    f.width_m = 0.001;
    f.contrast = 0.6;
    spec.flaws.push_back(f);
  }
  const app::TrialResult r = calibrateAndRun(spec);
  ASSERT_EQ(r.error, "");
  ASSERT_EQ(r.flaws.size(), 4u);
  double corrected = 0.0, linear = 0.0, max_roll = 0.0;
  for (const app::FlawResult& f : r.flaws) {
    ASSERT_TRUE(f.record.has_value()) << "flaw at " << f.truth.start_m << " m not detected";
    ASSERT_TRUE(f.record->x2d_perspective_mm.has_value()) << f.record->x2d_note;
    ASSERT_TRUE(f.record->mt_section_roll_deg.has_value());
    const double e = f.record->detection.x2d_mm - f.truth.across_m * 1e3;
    const double e_linear = e - *f.record->x2d_perspective_mm;
    std::printf("  face %s across %5.1f mm: section roll %+.2f deg, x_2d off %+.3f mm (linear mapping %+.3f mm)\n",
                sim::toString(f.truth.face), f.truth.across_m * 1e3, *f.record->mt_section_roll_deg, e, e_linear);
    corrected += std::abs(e) / 4.0;
    linear += std::abs(e_linear) / 4.0;
    max_roll = std::max(max_roll, std::abs(*f.record->mt_section_roll_deg));
  }
  EXPECT_GT(max_roll, 2.0);
  EXPECT_LT(corrected, 0.2);
  EXPECT_GT(linear, 2.0 * corrected);

  // Switched off, x_2d is the linear mapping's and the record says nothing of perspective.
  app::TrialSpec off = spec;
  off.controller.x2d_perspective = false;
  const app::TrialResult o = calibrateAndRun(off);
  ASSERT_EQ(o.error, "");
  for (const app::FlawResult& f : o.flaws) {
    ASSERT_TRUE(f.record.has_value());
    EXPECT_FALSE(f.record->x2d_perspective_mm.has_value());
  }
}

TEST(TrialCalibration, AnImpossibleProcedureIsRefusedByName) {
  const app::TrialSpec spec = shortLine("fused");
  app::CalibrationProcedure p;
  p.placements = 0;
  p.placement_spacing_m = -1.0;
  const app::CalibrationOutcome c = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, p);
  EXPECT_NE(c.error.find("calibration.placements"), std::string::npos) << c.error;
  EXPECT_NE(c.error.find("calibration.placement_spacing_m"), std::string::npos) << c.error;
  app::CalibrationProcedure too_far;
  too_far.placement_spacing_m = 3.0;  // 21 m: the dots would lie off a 14 m billet
  const app::CalibrationOutcome f = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, too_far);
  EXPECT_NE(f.error.find("calibration.placement_spacing_m"), std::string::npos) << f.error;
  app::CalibrationProcedure finder;
  finder.dot_min_increase = 0;
  finder.dot_window_half_px = 1;
  finder.dot_depth_gate_m = 0.0;
  finder.dot_residual_gate_m = std::numeric_limits<double>::quiet_NaN();
  const app::CalibrationOutcome g = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, finder);
  for (const char* key : {"calibration.dot_min_increase", "calibration.dot_window_half_px", "calibration.dot_depth_gate_mm",
                          "calibration.dot_residual_gate_mm"})
    EXPECT_NE(g.error.find(key), std::string::npos) << key << ": " << g.error;
}

// The deviation budget (audit against the twin's truth): a calibration made wrong on purpose by
// 1 mm along the world's X shows as the calibration term, by where a vertical tool lands on a
// 45 degree face (sqrt 2 mm across it), and leaves the other terms as they were.
TEST(DeviationBudget, AMiscalibrationShowsAsTheCalibrationTerm) {
  const app::TrialSpec spec = shortLine("fused");
  const app::CalibrationOutcome cal = app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1);
  ASSERT_EQ(cal.error, "");
  app::CalibrationOutcome off = cal;
  // +1 mm along world X, in M: p_M + R_MW (1 mm, 0, 0).
  off.cam3d_to_manip.t += spec.line.twin.manipulator.T_world_M.linear().transpose() * Eigen::Vector3d(0.001, 0, 0);
  const app::TrialResult a = app::runTrial(spec, cal, 1000);
  const app::TrialResult b = app::runTrial(spec, off, 1000);
  ASSERT_EQ(a.error, "");
  ASSERT_EQ(b.error, "");
  ASSERT_EQ(a.flaws.size(), 1u);
  ASSERT_EQ(b.flaws.size(), 1u);
  ASSERT_TRUE(a.flaws[0].budget.has_value()) << a.flaws[0].outcome << " " << a.flaws[0].reason;
  ASSERT_TRUE(b.flaws[0].budget.has_value()) << b.flaws[0].outcome << " " << b.flaws[0].reason;
  const app::DeviationBudget& ga = *a.flaws[0].budget;
  const app::DeviationBudget& gb = *b.flaws[0].budget;
  // Quiet line: every term small with the calibration found.
  for (double v : {ga.relocalization_mm, ga.calibration_mm, ga.transport_mm, ga.chalk_mm}) EXPECT_LT(std::abs(v), 0.3);
  EXPECT_NEAR(ga.refresh_mm, 0.0, 1e-9);
  EXPECT_NEAR(gb.calibration_mm - ga.calibration_mm, std::sqrt(2.0), 0.02);
  EXPECT_NEAR(gb.relocalization_mm, ga.relocalization_mm, 1e-9);
  EXPECT_NEAR(gb.transport_mm, ga.transport_mm, 0.05);
  // The chalk really went there: the signed deviation moved by as much.
  EXPECT_NEAR((b.flaws[0].deviation.mean_dev_m - a.flaws[0].deviation.mean_dev_m) * 1e3, std::sqrt(2.0), 0.1);
}

// Every numeric scenario key at either end of the range its files accept: the scenario is either
// refused by name before anything runs (a cross-key check, or TrialSpec::validate, which `run`,
// `sweep`, `sim`, `marks`, `line` and `replay` call), or the twin takes its line and its billet.
// Never an exception from inside the twin (before, billet.bow_mm 80 was in the scenario's range
// and the twin threw on it: "internal error", exit 70).
TEST(TrialSpecFromScenario, EveryNumericKeyAtEitherEndIsRefusedByNameOrTakenByTheTwin) {
  const std::string nominal = std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml";
  const std::vector<scenarios::NumericKey> keys = scenarios::numericKeys();
  ASSERT_GT(keys.size(), 50u);
  int refused = 0, taken = 0;
  for (const scenarios::NumericKey& k : keys) {
    for (double v : {k.lo, k.hi}) {
      std::ostringstream set;
      set << k.key << "=" << std::setprecision(17) << v;
      SCOPED_TRACE(set.str());
      app::TrialSpec spec;
      try {
        spec = app::scenarioTrialSpec(scenarios::loadScenario(nominal, {set.str()}));
      } catch (const scenarios::ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("nominal.yaml"), std::string::npos) << e.what();
        ++refused;
        continue;
      }
      if (!spec.validate().empty()) {
        ++refused;
        continue;
      }
      EXPECT_NO_THROW({
        hal::SimLine line(app::trialLineConfig(spec), 1);
        const int b = line.twin().addBillet(spec.billet, {}, spec.head_start_y_m);
        line.twin().stepFor(0.05);
        EXPECT_EQ(line.twin().physicsFault(), "");
        EXPECT_GE(b, 0);
      });
      ++taken;
    }
  }
  // Most ends are real settings the twin runs; a few are refused by a rule across keys.
  EXPECT_GT(taken, refused);
  EXPECT_GT(refused, 0);
}


// More random flaws than fit on a billet, the clearance apart between the margins: those that
// fit are drawn, and the billet's alarm says how many of how many; none is placed too close.
TEST(TrialFlaws, MoreRandomFlawsThanFitAreSaidNotCrowdedOn) {
  const app::TrialSpec spec = app::scenarioTrialSpec(scenarios::loadScenario(
      std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml", {"billet.length_m=6", "flaws.per_billet=12", "billet.count=2"}));
  ASSERT_EQ(spec.validate(), "");
  std::vector<std::string> alarms;
  const auto flaws = app::trialFlaws(spec, 1000, alarms);
  ASSERT_EQ(flaws.size(), 2u);
  ASSERT_EQ(alarms.size(), 2u) << "one for each billet";
  for (size_t b = 0; b < flaws.size(); ++b) {
    const auto& fl = flaws[b];
    EXPECT_LT(fl.size(), 12u);
    EXPECT_GE(fl.size(), 3u);
    EXPECT_EQ(alarms[b], "billet " + std::to_string(b) + ": only " + std::to_string(fl.size()) +
                             " of the 12 random flaws asked for fit on it, 0.35 m apart between the margins "
                             "(flaws.per_billet, flaws.max_length_mm)");
    for (size_t i = 0; i < fl.size(); ++i) {
      EXPECT_GE(fl[i].start_m, spec.flaw_head_margin_m - 1e-12);
      EXPECT_LE(fl[i].start_m + fl[i].length_m, spec.billet.length_m - spec.flaw_tail_margin_m + 1e-12);
      for (size_t j = 0; j < i; ++j) {
        const bool apart = fl[i].start_m >= fl[j].start_m + fl[j].length_m + 0.35 - 1e-12 ||
                           fl[j].start_m >= fl[i].start_m + fl[i].length_m + 0.35 - 1e-12;
        EXPECT_TRUE(apart) << "flaws " << fl[j].id << " and " << fl[i].id;
      }
    }
  }
  std::vector<std::string> again;
  const auto same = app::trialFlaws(spec, 1000, again);
  ASSERT_EQ(same.size(), flaws.size());
  for (size_t b = 0; b < same.size(); ++b) {
    ASSERT_EQ(same[b].size(), flaws[b].size());
    for (size_t i = 0; i < same[b].size(); ++i) EXPECT_EQ(same[b][i].start_m, flaws[b][i].start_m) << "the same seed";
  }
}

// The flaws the nominal scenario draws for its first trial (seed 1000), to 4 ULPs: every
// report of every seed rests on these draws (std::mt19937_64 through libstdc++'s
// uniform_real_distribution), so a change in their order or number must show here, not be found
// later in reports that no longer match.
TEST(TrialFlaws, TheNominalScenariosFirstTrialDrawsTheseFlaws) {
  const app::TrialSpec spec =
      app::scenarioTrialSpec(scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml"));
  std::vector<std::string> alarms;
  const auto flaws = app::trialFlaws(spec, 1000, alarms);
  EXPECT_TRUE(alarms.empty());
  struct Want {
    sim::BilletFace face;
    double start_m, length_m, across_m, width_m, contrast;
  };
  const Want want[] = {
      {sim::BilletFace::kB, 4.5648399300975031, 0.064461279297353527, 0.022648500315307143, 0.0019792778430493966,
       0.59419364579468215},
      {sim::BilletFace::kB, 6.6879878361903025, 0.14862119185214248, 0.11357566232985795, 0.0014580641388381996,
       0.45127158318546678},
      {sim::BilletFace::kA, 9.3085981111432563, 0.32011059663409974, 0.015565216861695286, 0.0019460411682110357,
       0.55144899404140724},
      {sim::BilletFace::kA, 1.6711454027125572, 0.1844008909683596, 0.1036772586340915, 0.0019561254723603465,
       0.72130873670262474},
  };
  ASSERT_EQ(flaws.size(), 1u);
  std::ostringstream drawn;  // what was drawn, in full, in the form of want[]
  drawn << std::setprecision(17) << "drawn:\n";
  for (const sim::FlawLine& f : flaws[0])
    drawn << "{sim::BilletFace::" << (f.face == sim::BilletFace::kA ? "kA" : "kB") << ", " << f.start_m << ", "
          << f.length_m << ", " << f.across_m << ", " << f.width_m << ", " << f.contrast << "},\n";
  SCOPED_TRACE(drawn.str());
  ASSERT_EQ(flaws[0].size(), std::size(want));
  for (size_t i = 0; i < std::size(want); ++i) {
    const sim::FlawLine& f = flaws[0][i];
    SCOPED_TRACE(i);
    EXPECT_EQ(f.id, static_cast<int>(i) + 1);
    EXPECT_EQ(f.face, want[i].face);
    EXPECT_DOUBLE_EQ(f.start_m, want[i].start_m);
    EXPECT_DOUBLE_EQ(f.length_m, want[i].length_m);
    EXPECT_DOUBLE_EQ(f.across_m, want[i].across_m);
    EXPECT_DOUBLE_EQ(f.width_m, want[i].width_m);
    EXPECT_DOUBLE_EQ(f.contrast, want[i].contrast);
  }
}

// flaws.at_ends with faces: pairs: the first pair at the head margin and the second at the tail
// margin, each partner on the other face within 20 mm of it and inside the margins.
TEST(TrialFlaws, PairsAtTheEndsSitAtTheMargins) {
  const app::TrialSpec spec = app::scenarioTrialSpec(scenarios::loadScenario(
      std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml",
      {"flaws.per_billet=4", "flaws.faces=pairs", "flaws.at_ends=true", "billet.count=3"}));
  ASSERT_EQ(spec.validate(), "");
  std::vector<std::string> alarms;
  const auto flaws = app::trialFlaws(spec, 1000, alarms);
  EXPECT_TRUE(alarms.empty()) << alarms.front();
  const double head = spec.flaw_head_margin_m, tail_end = spec.billet.length_m - spec.flaw_tail_margin_m;
  for (const auto& fl : flaws) {
    ASSERT_EQ(fl.size(), 4u);
    EXPECT_DOUBLE_EQ(fl[0].start_m, head);
    EXPECT_DOUBLE_EQ(fl[2].start_m + fl[2].length_m, tail_end);
    for (int p : {0, 2}) {
      const sim::FlawLine& a = fl[static_cast<size_t>(p)];
      const sim::FlawLine& b = fl[static_cast<size_t>(p + 1)];
      EXPECT_NE(a.face, b.face);
      EXPECT_EQ(a.length_m, b.length_m);
      EXPECT_LE(std::abs(b.start_m - a.start_m), 0.02 + 1e-12);
      EXPECT_GE(b.start_m, head - 1e-12);
      EXPECT_LE(b.start_m + b.length_m, tail_end + 1e-12);
    }
  }
}
