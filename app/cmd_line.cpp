// `billetmark line`: the line controller on the plant's devices (a site file naming the `aravis`
// and `modbus` backends, the steady clock), until stopped; what it did with each flaw as it
// happens, and report.json at the end. With --record, the session for `billetmark replay`.
#include <atomic>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <memory>
#include <sstream>

#include "cli_error.hpp"
#include "commands.hpp"
#include "hal/plant_backends.hpp"
#include "hal/registry.hpp"
#include "hal/session.hpp"
#include "json_out.hpp"
#include "run_support.hpp"
#include "scenarios/calibration_file.hpp"
#include "scenarios/scenario.hpp"
#include "scenarios/site_file.hpp"
#include "trial.hpp"

namespace billetmark::app {

namespace fs = std::filesystem;

namespace {

std::atomic<bool> g_stop{false};
extern "C" void onStopSignal(int) { g_stop = true; }

struct LineOptions {
  std::string site;
  std::string scenario;
  std::vector<std::string> sets;
  std::string calibration;
  std::string mode;
  double duration_s = 0.0;
  std::string out_dir;
  std::string record;
  bool fake_camera = false;
};

std::string num(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

std::string flawLine(const line::FlawRecord& r) {
  std::ostringstream s;
  s << "flaw " << r.id << " (billet " << r.billet << ", face " << pipeline::toString(r.detection.face) << ", x_2d "
    << std::fixed << std::setprecision(1) << r.detection.x2d_mm << " mm, from " << r.detection.start_mm << " mm, "
    << r.detection.length_mm << " mm long)";
  return s.str();
}

int lineCommand(const LineOptions& o) {
  scenarios::Scenario sc = scenarios::loadScenario(o.scenario, o.sets);
  if (!o.mode.empty()) sc.mode = o.mode;
  TrialSpec spec = scenarioTrialSpec(sc);
  const std::string err = spec.validate();
  if (!err.empty()) throw CliError(sc.origin + ": " + err);
  spec.site = scenarios::loadSiteFile(o.site);
  if (spec.site.clock != "steady")
    throw CliError(o.site + ": clock is " + spec.site.clock +
                   ": the plant runs on wall time (clock: steady); the twin is `billetmark run`");
  const scenarios::CalibrationFile calf = scenarios::loadCalibrationFile(o.calibration);
  CalibrationOutcome cal;
  cal.cam3d_to_manip = calf.T_manip_cam3d;
  cal.rms_mm = calf.rms_m * 1e3;
  // The static 2D camera calibration, when the file has one (calibrate --mt-pairs): mode none and
  // the fallback of a flaw without a 3D result. Without it, such a flaw is left unmarked.
  cal.static_calibrated = calf.static_2d.has_value();
  if (calf.static_2d) {
    cal.static_a = {calf.static_2d->a.origin_m, calf.static_2d->a.direction};
    cal.static_b = {calf.static_2d->b.origin_m, calf.static_2d->b.direction};
  }
  const line::ControllerConfig cc = trialControllerConfig(spec, cal);
  const std::string cerr = cc.validate();
  if (!cerr.empty()) throw CliError(cerr);
  if (o.duration_s < 0) throw CliError("--duration-s must be >= 0 (0: until stopped)");
  if (!o.record.empty() && fs::exists(fs::path(o.record) / "session.json"))
    throw CliError("--record: " + o.record + " already holds a session (choose a new folder)");
  std::error_code ec;
  fs::create_directories(o.out_dir, ec);
  if (ec) throw CliError("cannot create " + o.out_dir + ": " + ec.message());

  // The plant's devices: a sim device has no twin to run on here, and says so.
  if (o.fake_camera) hal::enableAravisFakeCamera();
  hal::AssembledDevices devices;
  const std::string dev_err = hal::builtinRegistry().assemble(spec.site, nullptr, devices);
  if (!dev_err.empty()) throw CliError(dev_err);
  std::unique_ptr<hal::SessionRecorder> recorder;
  if (!o.record.empty()) {
    std::string rec_err;
    recorder = hal::SessionRecorder::create(o.record, devices, rec_err);
    if (!recorder) throw CliError("cannot record the session: " + rec_err);
  }
  const hal::AssembledDevices& d = recorder ? recorder->devices() : devices;
  // This command's own reads of the clock are not the controller's: they stay out of a recording.
  const hal::Clock& clock = *devices.clock;
  line::LineController ctl(cc, {d.clock, d.camera_a, d.camera_b, d.camera3d, d.e1, d.e2, d.manipulator, d.io});

  std::signal(SIGINT, onStopSignal);
  std::signal(SIGTERM, onStopSignal);
  std::cout << "line " << spec.site.name << " (" << o.site << "), " << sc.mode << ", calibration " << o.calibration
            << (cal.static_calibrated ? " (with the static 2D calibration)"
                                      : " (no static 2D calibration: a flaw without a 3D result stays unmarked)")
            << (o.duration_s > 0 ? ", for " + num(o.duration_s) + " s" : std::string(", until stopped (Ctrl-C)"))
            << std::endl;
  // What happens to each flaw, said as it happens (checked at every tick of the controller).
  std::map<int, line::Outcome> said;
  size_t alarms_said = 0, problems_said = 0;
  auto report = [&] {
    for (const auto& r : ctl.flaws()) {
      const auto it = said.find(r.id);
      if (it == said.end()) {
        std::cout << std::fixed << std::setprecision(2) << "t = " << clock.nowS() << " s: " << flawLine(r)
                  << " detected" << std::endl;
        said[r.id] = line::Outcome::kPending;  // a flaw settled in the tick it came is said twice
      }
      if (said[r.id] != r.outcome) {
        std::cout << std::fixed << std::setprecision(2) << "t = " << clock.nowS() << " s: flaw " << r.id << " "
                  << line::toString(r.outcome) << (r.reason.empty() ? "" : ": " + r.reason) << std::endl;
        said[r.id] = r.outcome;
      }
    }
    for (; alarms_said < ctl.alarms().size(); ++alarms_said) std::cout << "alarm: " << ctl.alarms()[alarms_said] << std::endl;
    for (; problems_said < ctl.frameProblems().size(); ++problems_said)
      std::cout << "frame: " << ctl.frameProblems()[problems_said] << std::endl;
  };
  const double t_end = o.duration_s > 0 ? clock.nowS() + o.duration_s : 1e300;
  long stop_event = -1;
  const std::string run_err = ctl.run(t_end, [&] {
    report();
    if (g_stop.load() && recorder && stop_event < 0) stop_event = recorder->clockEvents();
    return g_stop.load();
  });
  std::signal(SIGINT, SIG_DFL);
  std::signal(SIGTERM, SIG_DFL);
  if (!run_err.empty()) throw CliError(run_err);
  report();
  if (recorder) {
    const std::string rec_err = recorder->finish();
    if (!rec_err.empty()) throw CliError("the session was not recorded whole: " + rec_err);
    SessionInfo info;
    info.scenario_file = fs::absolute(o.scenario).string();
    info.sets = o.sets;
    info.mode = sc.mode;
    info.end = {t_end, stop_event};
    writeSessionJson(o.record, info, cal, ctl.flaws());
  }

  Json flaws = Json::array();
  int marked = 0, unmarked = 0;
  for (const auto& r : ctl.flaws()) {
    Json targets = Json::array();
    for (const auto& c : r.commanded) targets.push_back({{"t_s", rounded(c.t_s, 1e-3)}, {"target_manip_mm", vec(c.target_m, 1e3, 1e-3)}});
    flaws.push_back({{"id", r.id},
                     {"billet", r.billet},
                     {"face", pipeline::toString(r.detection.face)},
                     {"x2d_mm", rounded(r.detection.x2d_mm, 1e-3)},
                     {"start_mm", rounded(r.detection.start_mm, 1e-3)},
                     {"length_mm", rounded(r.detection.length_mm, 1e-3)},
                     {"method", r.method},
                     {"fusion_branch", r.fusion_branch},
                     {"sif_along_mm", r.sif_along_m ? Json(rounded(*r.sif_along_m * 1e3, 1e-3)) : Json(nullptr)},
                     {"start_past_plane_mm",
                      r.start_past_plane_m ? Json(rounded(*r.start_past_plane_m * 1e3, 1e-3)) : Json(nullptr)},
                     {"outcome", line::toString(r.outcome)},
                     {"reason", r.reason},
                     {"t_press_s", rounded(r.t_press_s, 1e-3)},
                     {"t_lift_s", rounded(r.t_lift_s, 1e-3)},
                     {"chalk_holder", chalkHolderJson(r)},
                     {"targets_sent", targets}});
    marked += r.outcome == line::Outcome::kMarked || r.outcome == line::Outcome::kMarkedFallback;
    unmarked += r.outcome == line::Outcome::kUnmarked;
  }
  std::vector<const line::FlawRecord*> records;
  for (const auto& r : ctl.flaws()) records.push_back(&r);
  const line::DescriptorAlong along = line::descriptorAlong(records);
  Json devs = Json::object();
  for (hal::Role r : hal::kAllRoles) devs[hal::toString(r)] = spec.site.choice(r).backend;
  Json out = {{"site", {{"name", spec.site.name}, {"file", o.site}, {"clock", spec.site.clock}, {"devices", devs}}},
              {"scenario_file", sc.origin},
              {"mode", sc.mode},
              {"calibration_file", o.calibration},
              {"static_2d_calibrated", cal.static_calibrated},
              {"ran_s", rounded(clock.nowS(), 1e-3)},
              {"stopped", g_stop.load() ? "signal" : "duration"},
              {"flaws", flaws},
              {"summary", {{"flaws", ctl.flaws().size()}, {"marked", marked}, {"unmarked", unmarked},
                           {"descriptor_along", descriptorAlongJson(along)}}},
              {"alarms", ctl.alarms()},
              {"frame_problems", ctl.frameProblems()}};
  const fs::path path = fs::path(o.out_dir) / "report.json";
  std::ofstream(path) << out.dump(2) << "\n";
  if (!fs::exists(path)) throw CliError("cannot write " + path.string());
  std::cout << "line stopped after " << std::fixed << std::setprecision(1) << clock.nowS() << " s: "
            << ctl.flaws().size() << " flaw(s), " << marked << " marked, " << unmarked << " unmarked; "
            << ctl.alarms().size() << " alarm(s), " << ctl.frameProblems().size() << " frame problem(s)\n";
  // On commissioning: a steady offset here is the 3D camera's exposure_delay_ms to correct.
  if (sc.mode == "fused" || sc.mode == "descriptor" || sc.mode == "line") std::cout << descriptorAlongLine(along) << "\n";
  std::cout << "report: " << path.string() << "\n";
  return 0;
}

}  // namespace

Command addLineCommand(CLI::App& app) {
  auto o = std::make_shared<LineOptions>();
  app.add_option("--site", o->site, "Site file: the plant's devices (clock: steady)")->required()->check(CLI::ExistingFile);
  app.add_option("--scenario", o->scenario,
                 "Scenario YAML: the line's layout, cameras and pipeline settings (its twin keys are not used)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--set", o->sets, "Override a scenario key: key.path=value (repeatable)");
  app.add_option("--calibration", o->calibration, "3D camera -> manipulator calibration (`billetmark calibrate --out`)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--mode", o->mode, "Relocalization mode: projection, descriptor, fused, line (none needs a static 2D calibration)");
  app.add_option("--duration-s", o->duration_s, "Stop after this long, s (0: at Ctrl-C or SIGTERM)")->capture_default_str();
  app.add_option("--out", o->out_dir, "Write report.json here")->required();
  app.add_option("--record", o->record, "Record every device call and frame into this new folder, for `billetmark replay`");
  app.add_flag("--fake-camera", o->fake_camera,
               "Make Aravis' fake GigE camera (id Fake_1) findable, to try the line without a camera");
  return [o] { return lineCommand(*o); };
}

}  // namespace billetmark::app
