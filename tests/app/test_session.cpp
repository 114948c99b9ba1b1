// Recorded sessions: a trial's device calls recorded and played back to the controller through
// the `replay` devices (hal/session.hpp). The replay of an unchanged controller does exactly what
// the recorded one did; a changed one is caught at the first call it changes; a session that is
// not whole is refused by name.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

#include <unistd.h>

#include "calibration_codec.hpp"
#include "scenarios/scenario.hpp"
#include "trial.hpp"

using namespace billetmark;
namespace fs = std::filesystem;

namespace {

/// A short billet with two flaws on the nominal line (its perturbations on), the latency fixed
/// so that the timeline does not depend on how long the fits take in this process.
app::TrialSpec sessionLine() {
  app::TrialSpec spec = app::scenarioTrialSpec(scenarios::loadScenario(
      std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml",
      // The lift not led: its time then depends on nothing the chalk holder reads, so that a
      // recording without the holder's readings replays whole (below).
      {"billet.length_m=6", "flaws.per_billet=2", "latency.model=fixed_ms", "latency.fixed_ms=400",
       "marking.lift_lead_ms=0"}));
  return spec;
}

const app::CalibrationOutcome& calibration() {
  static const app::CalibrationOutcome cal = [] {
    app::CalibrationProcedure one;
    one.placements = 1;
    const app::TrialSpec spec = sessionLine();
    return app::calibrateInTwin(spec.line, spec.controller.chalk_offset_m, 1, one);
  }();
  return cal;
}

/// A folder of this process under the test's temporary directory (ctest runs the tests of this
/// file in processes of their own, at the same time).
/// Removed when the process ends (a recorded session of this short line is about 60 MB).
struct TempFolders {
  std::vector<fs::path> paths;
  ~TempFolders() {
    std::error_code ec;
    for (const auto& p : paths) fs::remove_all(p, ec);
  }
} temp_folders;

fs::path tempPath(const std::string& name) {
  const fs::path p = fs::path(testing::TempDir()) / (name + "_" + std::to_string(::getpid()));
  temp_folders.paths.push_back(p);
  return p;
}

/// A recorded trial, made once for every test here (each works on its own copy).
struct Recorded {
  std::string dir;
  app::TrialResult result;
};
const Recorded& recorded() {
  static const Recorded r = [] {
    Recorded out;
    out.dir = tempPath("billetmark_session").string();
    fs::remove_all(out.dir);
    app::TrialSpec spec = sessionLine();
    spec.record_dir = out.dir;
    out.result = app::runTrial(spec, calibration(), 1000);
    return out;
  }();
  return r;
}

/// Where the recorded run stopped, as session.json keeps it for `billetmark replay`.
app::RecordedEnd endOf(const Recorded& r) { return {r.result.record_t_end_s, r.result.record_done_event}; }

std::string copyOf(const std::string& dir, const std::string& name) {
  const fs::path to = tempPath(name);
  fs::remove_all(to);
  fs::copy(dir, to, fs::copy_options::recursive);
  return to.string();
}

std::vector<std::string> linesOf(const fs::path& p) {
  std::ifstream in(p);
  std::vector<std::string> v;
  for (std::string l; std::getline(in, l);) v.push_back(l);
  return v;
}
void writeLines(const fs::path& p, const std::vector<std::string>& v) {
  std::ofstream out(p);
  for (const auto& l : v) out << l << "\n";
}

}  // namespace

TEST(Session, AReplayedTrialDoesExactlyWhatTheRecordedOneDid) {
  ASSERT_EQ(calibration().error, "");
  const Recorded& rec = recorded();
  ASSERT_EQ(rec.result.error, "");
  ASSERT_EQ(rec.result.records.size(), 2u) << "both flaws detected";
  for (const auto& r : rec.result.records) ASSERT_EQ(line::toString(r.outcome), std::string("marked")) << r.reason;
  EXPECT_TRUE(fs::exists(fs::path(rec.dir) / "clock.tsv"));
  int frames = 0;
  for (const auto& e : fs::directory_iterator(fs::path(rec.dir) / "frames")) frames += e.path().extension() == ".png";
  EXPECT_GT(frames, 100) << "2D and 3D frames written";

  const app::ReplayResult rep = app::replayTrial(sessionLine(), calibration(), rec.dir, endOf(rec));
  ASSERT_EQ(rep.error, "");
  EXPECT_EQ(rep.calls_diverged, 0) << (rep.divergences.empty() ? "" : rep.divergences.front());
  EXPECT_TRUE(rep.unreplayed.empty()) << rep.unreplayed.front();
  EXPECT_GT(rep.calls_replayed, 10000);
  ASSERT_EQ(rep.records.size(), rec.result.records.size());
  for (size_t i = 0; i < rep.records.size(); ++i) {
    const line::FlawRecord& a = rec.result.records[i];
    const line::FlawRecord& b = rep.records[i];
    EXPECT_EQ(a.id, b.id);
    EXPECT_EQ(a.detection.x2d_mm, b.detection.x2d_mm) << "the same frames, bit for bit";
    EXPECT_EQ(a.detection.start_mm, b.detection.start_mm);
    EXPECT_EQ(a.outcome, b.outcome);
    EXPECT_EQ(a.t_press_s, b.t_press_s);
    ASSERT_EQ(a.commanded.size(), b.commanded.size());
    for (size_t k = 0; k < a.commanded.size(); ++k) EXPECT_EQ(a.commanded[k].target_m, b.commanded[k].target_m);
  }
}

TEST(Session, AChangedControllerIsCaughtAtTheFirstCallItChanges) {
  const Recorded& rec = recorded();
  ASSERT_EQ(rec.result.error, "");
  app::TrialSpec changed = sessionLine();
  changed.controller.overdraw_m += 0.003;  // the pen goes down 15 ms earlier at 0.2 m/s
  const app::ReplayResult rep = app::replayTrial(changed, calibration(), rec.dir, endOf(rec));
  ASSERT_EQ(rep.error, "");
  EXPECT_GT(rep.calls_diverged, 0);
  ASSERT_FALSE(rep.divergences.empty());
  // The first call it changes is the wait for the first flaw's pen, 15 ms earlier (the pen is
  // commanded at its time, between two ticks).
  EXPECT_EQ(rep.divergences.front().rfind("clock: ", 0), 0u) << rep.divergences.front();
  // The detections are the recording's (the frames are); the first stroke starts earlier. From
  // the divergence on, the devices answer as recorded at the time asked (the arm's state among
  // them), so a later stroke starts no later than the recording's.
  ASSERT_EQ(rep.records.size(), rec.result.records.size());
  ASSERT_FALSE(rep.records.empty());
  EXPECT_NEAR(rep.records[0].t_press_s, rec.result.records[0].t_press_s - 0.015, 0.002);
  for (size_t i = 0; i < rep.records.size(); ++i) {
    EXPECT_EQ(rep.records[i].detection.x2d_mm, rec.result.records[i].detection.x2d_mm);
    EXPECT_EQ(rep.records[i].outcome, rec.result.records[i].outcome) << i;
    EXPECT_GT(rep.records[i].t_press_s, 0.0) << i << ": pressed";
    EXPECT_LE(rep.records[i].t_press_s, rec.result.records[i].t_press_s + 1e-9) << i;
  }
}

// A session recorded before the controller read the chalk holder's sensor has no chalk calls:
// its manipulator replays as one without the sensor, and the rest of the recording still holds.
TEST(Session, ASessionRecordedWithoutChalkReadingsReplaysAsACellWithoutTheSensor) {
  const Recorded& rec = recorded();
  ASSERT_EQ(rec.result.error, "");
  for (const auto& r : rec.result.records) ASSERT_GT(r.chalk_readings, 0) << "the twin's holder was read";
  const std::string dir = copyOf(rec.dir, "billetmark_session_no_chalk");
  auto calls = linesOf(fs::path(dir) / "calls_manipulator.tsv");
  const size_t before = calls.size();
  calls.erase(std::remove_if(calls.begin(), calls.end(),
                             [](const std::string& l) { return l.find("\tchalk\t") != std::string::npos; }),
              calls.end());
  ASSERT_LT(calls.size(), before) << "the recording had chalk calls to take out";
  writeLines(fs::path(dir) / "calls_manipulator.tsv", calls);

  const app::ReplayResult rep = app::replayTrial(sessionLine(), calibration(), dir, endOf(rec));
  ASSERT_EQ(rep.error, "");
  EXPECT_EQ(rep.calls_diverged, 0) << (rep.divergences.empty() ? "" : rep.divergences.front());
  EXPECT_TRUE(rep.unreplayed.empty()) << rep.unreplayed.front();
  ASSERT_EQ(rep.records.size(), rec.result.records.size());
  for (size_t i = 0; i < rep.records.size(); ++i) {
    const line::FlawRecord& b = rep.records[i];
    EXPECT_EQ(b.outcome, rec.result.records[i].outcome) << b.reason;
    EXPECT_EQ(b.t_press_s, rec.result.records[i].t_press_s);
    EXPECT_EQ(b.chalk_readings, 0);
    EXPECT_EQ(b.chalk_read_failures, 0) << "not a sensor that failed: there is none";
    EXPECT_EQ(b.chalk_note.rfind("not measured", 0), 0u) << b.chalk_note;
  }
}

// A session recorded before the controller read the encoders' latches has no latch calls: its
// encoders replay as ones without a latch input, whose edges the controller places at the counts
// it read, as it did then. Made here as such a session would have been: from a line whose
// encoders latch nothing, its latch calls (answered "unsupported") taken out. (The controller
// reads the clock no more often for the latches, so nothing else of the recording differs.)
TEST(Session, ASessionRecordedWithoutLatchesReplaysAsEncodersWithoutThem) {
  const Recorded& latched = recorded();
  ASSERT_EQ(latched.result.error, "");
  for (const char* e : {"calls_e1.tsv", "calls_e2.tsv"}) {
    const auto calls = linesOf(fs::path(latched.dir) / e);
    EXPECT_GE(std::count_if(calls.begin(), calls.end(),
                            [](const std::string& l) { return l.find("\tlatch\t") != std::string::npos; }),
              2)
        << e << ": the twin's encoders latched the head and the tail";
  }
  app::TrialSpec spec = sessionLine();
  spec.line.latch_eyes = false;
  const std::string dir = tempPath("billetmark_session_no_latch").string();
  fs::remove_all(dir);
  spec.record_dir = dir;
  const app::TrialResult rec = app::runTrial(spec, calibration(), 1000);
  ASSERT_EQ(rec.error, "");
  ASSERT_EQ(rec.records.size(), 2u);
  for (const char* e : {"calls_e1.tsv", "calls_e2.tsv"}) {
    auto calls = linesOf(fs::path(dir) / e);
    const size_t before = calls.size();
    calls.erase(std::remove_if(calls.begin(), calls.end(),
                               [](const std::string& l) { return l.find("\tlatch\t") != std::string::npos; }),
                calls.end());
    ASSERT_LT(calls.size(), before) << e << ": the recording had latch calls to take out";
    writeLines(fs::path(dir) / e, calls);
  }
  const app::ReplayResult rep =
      app::replayTrial(sessionLine(), calibration(), dir, {rec.record_t_end_s, rec.record_done_event});
  ASSERT_EQ(rep.error, "");
  EXPECT_EQ(rep.calls_diverged, 0) << (rep.divergences.empty() ? "" : rep.divergences.front());
  EXPECT_TRUE(rep.unreplayed.empty()) << rep.unreplayed.front();
  ASSERT_EQ(rep.records.size(), rec.records.size());
  for (size_t i = 0; i < rep.records.size(); ++i) {
    EXPECT_EQ(rep.records[i].detection.start_mm, rec.records[i].detection.start_mm);
    EXPECT_EQ(rep.records[i].outcome, rec.records[i].outcome);
    EXPECT_EQ(rep.records[i].t_press_s, rec.records[i].t_press_s);
  }
}

TEST(Session, ASessionThatIsNotWholeIsRefusedByName) {
  const Recorded& rec = recorded();
  ASSERT_EQ(rec.result.error, "");
  {
    const std::string dir = copyOf(rec.dir, "billetmark_session_unfinished");
    auto clock = linesOf(fs::path(dir) / "clock.tsv");
    ASSERT_EQ(clock.back().rfind("#end", 0), 0u);
    clock.pop_back();
    writeLines(fs::path(dir) / "clock.tsv", clock);
    const app::ReplayResult rep = app::replayTrial(sessionLine(), calibration(), dir, endOf(rec));
    EXPECT_NE(rep.error.find("clock.tsv: no #end line"), std::string::npos) << rep.error;
  }
  {
    const std::string dir = copyOf(rec.dir, "billetmark_session_corrupt");
    auto calls = linesOf(fs::path(dir) / "calls_e2.tsv");
    ASSERT_GT(calls.size(), 10u);
    calls[5] = "12.5\tread\t\tnot-a-status\t\t12.5\t3\t";
    writeLines(fs::path(dir) / "calls_e2.tsv", calls);
    const app::ReplayResult rep = app::replayTrial(sessionLine(), calibration(), dir, endOf(rec));
    EXPECT_NE(rep.error.find("calls_e2.tsv:6: expected 8 tab-separated fields"), std::string::npos) << rep.error;
  }
  {
    const app::ReplayResult rep =
        app::replayTrial(sessionLine(), calibration(), tempPath("no_such_session").string(), endOf(rec));
    EXPECT_NE(rep.error.find("not a recorded session"), std::string::npos) << rep.error;
  }
}

TEST(Session, ALostFrameIsTheCamerasFaultNotACrash) {
  const Recorded& rec = recorded();
  ASSERT_EQ(rec.result.error, "");
  const std::string dir = copyOf(rec.dir, "billetmark_session_lost_frame");
  std::vector<std::string> frames_a;
  for (const auto& e : fs::directory_iterator(fs::path(dir) / "frames")) {
    const std::string n = e.path().filename().string();
    if (n.rfind("camera_a_", 0) == 0) frames_a.push_back(n);
  }
  ASSERT_FALSE(frames_a.empty());
  std::sort(frames_a.begin(), frames_a.end());
  const std::string lost = frames_a[frames_a.size() / 2];
  ASSERT_TRUE(fs::remove(fs::path(dir) / "frames" / lost));
  const app::ReplayResult rep = app::replayTrial(sessionLine(), calibration(), dir, endOf(rec));
  ASSERT_EQ(rep.error, "");
  bool said = false;
  for (const auto& a : rep.alarms) said |= a.find(lost) != std::string::npos;
  EXPECT_TRUE(said) << "the lost frame is named in an alarm";
  // Both flaws are still accounted for (detected and given an outcome, or not seen at all if
  // the frame held them: then the replay reports fewer, and says why above).
  for (const auto& r : rep.records) EXPECT_NE(r.outcome, line::Outcome::kPending);
}

namespace {

/// Every field set to something no default has (and doubles that do not round in decimal).
app::CalibrationOutcome everyFieldSet() {
  app::CalibrationOutcome c;
  c.error = "calibration: a, \"quoted\"\nmessage";
  c.cam3d_to_manip.R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  c.cam3d_to_manip.t = Eigen::Vector3d(0.1, -1.0 / 3.0, 2.0 / 7.0);
  c.rms_mm = 0.4567891234;
  c.points = 61;
  c.placements = 8;
  c.flagged = 3;
  c.static_a = {Eigen::Vector3d(0.11, 0.22, 0.33), Eigen::Vector3d(0.6, 0.0, -0.8)};
  c.static_b = {Eigen::Vector3d(-0.11, 1e-17, 3e5), Eigen::Vector3d(0.0, 0.8, 0.6)};
  c.static_calibrated = false;
  c.static_rms_a_mm = 0.123;
  c.static_rms_b_mm = 0.321;
  c.pairs = {{1, {0.1, 0.2, 0.3}, {0.4, 0.5, 0.6}}, {7, {-0.1, -0.2, -0.3}, {1.0 / 3.0, 0.0, -0.0}}};
  c.mt_pairs = {{2, pipeline::Face::kB, 0.0421, {0.7, 0.8, 0.9}}};
  c.angle_to_truth_deg = 0.0123;
  c.translation_to_truth_mm = 0.456;
  return c;
}

TEST(CalibrationCodec, RoundTripsEveryFieldToTheBit) {
  const app::CalibrationOutcome c = everyFieldSet();
  const app::CalibrationOutcome d = app::decodeCalibration(app::encodeCalibration(c));
  EXPECT_EQ(d.error, c.error);
  EXPECT_EQ(d.cam3d_to_manip.R, c.cam3d_to_manip.R);
  EXPECT_EQ(d.cam3d_to_manip.t, c.cam3d_to_manip.t);
  EXPECT_EQ(d.rms_mm, c.rms_mm);
  EXPECT_EQ(d.points, c.points);
  EXPECT_EQ(d.placements, c.placements);
  EXPECT_EQ(d.flagged, c.flagged);
  EXPECT_EQ(d.static_a.origin_m, c.static_a.origin_m);
  EXPECT_EQ(d.static_a.direction, c.static_a.direction);
  EXPECT_EQ(d.static_b.origin_m, c.static_b.origin_m);
  EXPECT_EQ(d.static_b.direction, c.static_b.direction);
  EXPECT_EQ(d.static_calibrated, c.static_calibrated);
  EXPECT_EQ(d.static_rms_a_mm, c.static_rms_a_mm);
  EXPECT_EQ(d.static_rms_b_mm, c.static_rms_b_mm);
  ASSERT_EQ(d.pairs.size(), c.pairs.size());
  for (size_t i = 0; i < c.pairs.size(); ++i) {
    EXPECT_EQ(d.pairs[i].id, c.pairs[i].id);
    EXPECT_EQ(d.pairs[i].p_manip_m, c.pairs[i].p_manip_m);
    EXPECT_EQ(d.pairs[i].q_cam_m, c.pairs[i].q_cam_m);
  }
  EXPECT_TRUE(std::signbit(d.pairs[1].q_cam_m.z()));
  ASSERT_EQ(d.mt_pairs.size(), 1u);
  EXPECT_EQ(d.mt_pairs[0].id, 2);
  EXPECT_EQ(d.mt_pairs[0].face, pipeline::Face::kB);
  EXPECT_EQ(d.mt_pairs[0].x2d_m, 0.0421);
  EXPECT_EQ(d.mt_pairs[0].p_manip_m, c.mt_pairs[0].p_manip_m);
  EXPECT_EQ(d.angle_to_truth_deg, c.angle_to_truth_deg);
  EXPECT_EQ(d.translation_to_truth_mm, c.translation_to_truth_mm);
}

TEST(CalibrationCodec, RefusesATruncatedOrOverlongMessage) {
  const std::string bytes = app::encodeCalibration(everyFieldSet());
  for (size_t cut : {size_t{0}, size_t{5}, bytes.size() / 2, bytes.size() - 1})
    EXPECT_THROW(app::decodeCalibration(bytes.substr(0, cut)), std::runtime_error) << "cut at " << cut;
  EXPECT_THROW(app::decodeCalibration(bytes + "x"), std::runtime_error);
}

}  // namespace
