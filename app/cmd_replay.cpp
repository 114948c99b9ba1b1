// `billetmark replay`: a session recorded by `run --record` played back to the controller
// through the `replay` devices (hal/session.hpp), and what it did compared with the recording.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <set>
#include <sstream>

#include "cli_error.hpp"
#include "commands.hpp"
#include "json_out.hpp"
#include "run_support.hpp"
#include "scenarios/config_error.hpp"
#include "scenarios/scenario.hpp"
#include "trial.hpp"

namespace billetmark::app {

namespace fs = std::filesystem;

namespace {

constexpr const char* kFormat = "billetmark-session-1";

Json exactVec(const Eigen::Vector3d& v) { return Json::array({v.x(), v.y(), v.z()}); }

Json recordJson(const line::FlawRecord& r) {
  Json commanded = Json::array();
  for (const auto& c : r.commanded) {
    Json j = {{"t_s", c.t_s}, {"target_m", exactVec(c.target_m)}};
    j["frame_s"] = c.frame_s ? Json(*c.frame_s) : Json(nullptr);
    commanded.push_back(j);
  }
  Json targets = Json::array();
  for (const auto& t : r.targets_m) targets.push_back(exactVec(t));
  return {{"id", r.id},
          {"billet", r.billet},
          {"face", pipeline::toString(r.detection.face)},
          {"x2d_mm", r.detection.x2d_mm},
          {"start_mm", r.detection.start_mm},
          {"length_mm", r.detection.length_mm},
          {"method", r.method},
          {"fusion_branch", r.fusion_branch},
          {"outcome", line::toString(r.outcome)},
          {"reason", r.reason},
          {"late", r.late},
          {"refreshes", r.refreshes},
          {"refresh_note", r.refresh_note},
          {"t_press_s", r.t_press_s},
          {"t_lift_s", r.t_lift_s},
          {"chalk_holder", chalkHolderJson(r)},
          {"targets_m", targets},
          {"commanded", commanded}};
}

Eigen::Vector3d vecOf(const Json& j, const std::string& what) {
  if (!j.is_array() || j.size() != 3) throw CliError("session.json: " + what + " is not 3 numbers");
  return {j[0].get<double>(), j[1].get<double>(), j[2].get<double>()};
}

/// A flaw's field, or null where the recording has none (a session from an older build).
Json field(const Json& j, const char* k) { return j.is_object() && j.contains(k) ? j.at(k) : Json(nullptr); }

/// The differences between a recorded flaw and the replay's (empty: the same), over what the
/// recording has.
std::vector<std::string> differences(const Json& a, const Json& b, double& max_target_mm) {
  std::vector<std::string> d;
  for (const char* k : {"billet", "face", "method", "fusion_branch", "outcome", "reason", "late", "refreshes",
                        "refresh_note", "chalk_holder"}) {
    if (field(a, k).is_null()) continue;
    if (field(a, k) != field(b, k)) d.push_back(std::string(k) + ": " + field(a, k).dump() + " -> " + field(b, k).dump());
  }
  for (const char* k : {"x2d_mm", "start_mm", "length_mm", "t_press_s", "t_lift_s"}) {
    const Json x = field(a, k), y = field(b, k);
    if (x.is_null()) continue;
    if (!x.is_number() || !y.is_number()) {
      if (x != y) d.push_back(std::string(k) + ": " + x.dump() + " -> " + y.dump());
      continue;
    }
    const double u = x.get<double>(), v = y.get<double>();
    if (std::abs(u - v) > 1e-9 * std::max(1.0, std::abs(u))) {
      std::ostringstream s;
      s << k << ": " << std::setprecision(10) << u << " -> " << v;
      d.push_back(s.str());
    }
  }
  const Json ca = field(a, "commanded"), cb = field(b, "commanded");
  if (!ca.is_array() || !cb.is_array()) {
    d.push_back("targets sent: not recorded");
    return d;
  }
  if (ca.size() != cb.size())
    d.push_back("targets sent: " + std::to_string(ca.size()) + " -> " + std::to_string(cb.size()));
  for (size_t i = 0; i < std::min(ca.size(), cb.size()); ++i) {
    const double dist = (vecOf(field(ca[i], "target_m"), "a target") - vecOf(field(cb[i], "target_m"), "a target")).norm() * 1e3;
    const Json ta = field(ca[i], "t_s"), tb = field(cb[i], "t_s");
    max_target_mm = std::max(max_target_mm, dist);
    // The times as the other numbers: the same to 1e-9 of their size (a clock summed in another
    // order differs in the last bits).
    const bool same_t = ta.is_number() && tb.is_number()
                            ? std::abs(ta.get<double>() - tb.get<double>()) <= 1e-9 * std::max(1.0, std::abs(ta.get<double>()))
                            : ta == tb;
    if (dist > 1e-6 || !same_t) {
      std::ostringstream s;
      s << "target " << i + 1 << ": moved by " << std::setprecision(4) << dist << " mm, sent at ";
      if (ta.is_number() && tb.is_number())
        s << std::setprecision(10) << ta.get<double>() << " -> " << tb.get<double>() << " s";
      else
        s << ta.dump() << " -> " << tb.dump() << " s";
      d.push_back(s.str());
    }
  }
  return d;
}

struct ReplayOptions {
  std::string session;
  std::string scenario;
  std::vector<std::string> sets;
  std::string mode;
  std::string out_dir;
};

int replayCommand(const ReplayOptions& o) {
  const fs::path dir(o.session);
  const fs::path meta_path = dir / "session.json";
  std::ifstream in(meta_path);
  if (!in) throw CliError("cannot read " + meta_path.string() + " (record a session with `billetmark run --record DIR`)");
  Json meta;
  try {
    meta = Json::parse(in);
  } catch (const std::exception& e) {
    throw CliError(meta_path.string() + ": not JSON: " + e.what());
  }
  SessionInfo info;
  CalibrationOutcome cal;
  Json recorded;
  try {
    if (meta.value("format", "") != kFormat)
      throw CliError(meta_path.string() + ": format is not " + std::string(kFormat));
    info.scenario_file = meta.at("scenario_file").get<std::string>();
    info.sets = meta.at("sets").get<std::vector<std::string>>();
    info.mode = meta.at("mode").get<std::string>();
    info.trial = meta.at("trial").get<int>();
    info.seed = meta.at("seed").get<std::uint64_t>();
    info.end.t_end_s = meta.at("run_end").at("t_end_s").get<double>();
    info.end.done_event = meta.at("run_end").at("done_at_clock_event").get<long>();
    const Json& c = meta.at("calibration");
    const Json& R = c.at("R");
    if (!R.is_array() || R.size() != 3) throw CliError(meta_path.string() + ": calibration.R is not 3 x 3");
    for (int i = 0; i < 3; ++i) cal.cam3d_to_manip.R.row(i) = vecOf(R[static_cast<size_t>(i)], "calibration.R").transpose();
    cal.cam3d_to_manip.t = vecOf(c.at("t_m"), "calibration.t_m");
    cal.static_a.origin_m = vecOf(c.at("static_a").at("origin_m"), "calibration.static_a");
    cal.static_a.direction = vecOf(c.at("static_a").at("direction"), "calibration.static_a");
    cal.static_b.origin_m = vecOf(c.at("static_b").at("origin_m"), "calibration.static_b");
    cal.static_b.direction = vecOf(c.at("static_b").at("direction"), "calibration.static_b");
    cal.static_calibrated = c.value("static_calibrated", true);
    recorded = meta.at("flaws");
    if (!recorded.is_array()) throw CliError(meta_path.string() + ": flaws is not a list");
  } catch (const Json::exception& e) {
    throw CliError(meta_path.string() + ": " + e.what());
  }
  // The scenario as recorded, then what this replay changes.
  std::vector<std::string> sets = info.sets;
  sets.insert(sets.end(), o.sets.begin(), o.sets.end());
  // The recorded path, unless this replay names the file (a session moved to another machine).
  if (!o.scenario.empty()) info.scenario_file = o.scenario;
  if (!fs::exists(info.scenario_file))
    throw CliError(meta_path.string() + ": the recorded scenario " + info.scenario_file +
                   " is not there any more (name it with --scenario)");
  scenarios::Scenario sc = scenarios::loadScenario(info.scenario_file, sets);
  sc.mode = o.mode.empty() ? info.mode : o.mode;
  line::RelocMode m;
  if (!line::parseRelocMode(sc.mode, m)) throw CliError("--mode: unknown mode " + sc.mode);
  const TrialSpec spec = scenarioTrialSpec(sc);
  const std::string err = spec.validate();
  if (!err.empty()) throw CliError(sc.origin + ": " + err);
  const ReplayResult res = replayTrial(spec, cal, dir.string(), info.end);
  if (!res.error.empty()) throw CliError(res.error);

  // What the controller did, flaw by flaw against the recording.
  std::map<int, Json> replayed;
  for (const auto& r : res.records) replayed[r.id] = recordJson(r);
  Json flaws = Json::array();
  int same = 0, changed = 0, missing = 0, added = 0;
  double max_target_mm = 0.0;
  std::set<int> seen;
  for (const Json& a : recorded) {
    if (!a.is_object() || !field(a, "id").is_number_integer())
      throw CliError(meta_path.string() + ": a flaw without an id");
    const int id = a.at("id").get<int>();
    seen.insert(id);
    Json f = {{"id", id}, {"recorded", a}};
    const auto it = replayed.find(id);
    if (it == replayed.end()) {
      f["replayed"] = nullptr;
      f["differences"] = Json::array({"not reported in the replay"});
      ++missing;
    } else {
      f["replayed"] = it->second;
      const auto d = differences(a, it->second, max_target_mm);
      f["differences"] = d;
      (d.empty() ? same : changed)++;
    }
    flaws.push_back(f);
  }
  for (const auto& [id, b] : replayed) {
    if (seen.count(id)) continue;
    flaws.push_back({{"id", id}, {"recorded", nullptr}, {"replayed", b},
                     {"differences", Json::array({"not reported in the recording"})}});
    ++added;
  }
  const bool identical = res.calls_diverged == 0 && changed == 0 && missing == 0 && added == 0 && res.unreplayed.empty();
  Json summary = {{"identical", identical},
                  {"calls_replayed", res.calls_replayed},
                  {"calls_diverged", res.calls_diverged},
                  {"divergences", res.divergences},
                  {"unreplayed", res.unreplayed},
                  {"flaws_recorded", recorded.size()},
                  {"flaws_replayed", res.records.size()},
                  {"flaws_same", same},
                  {"flaws_changed", changed},
                  {"flaws_missing", missing},
                  {"flaws_new", added},
                  {"max_target_change_mm", rounded(max_target_mm, 1e-6)},
                  {"recorded_clock_s", Json::array({res.start_s, res.end_s})},
                  {"wall_s", rounded(res.wall_s, 1e-3)}};
  Json report = {{"session", dir.string()}, {"scenario_file", info.scenario_file}, {"sets", sets},
                 {"mode", sc.mode}, {"trial", info.trial}, {"summary", summary}, {"flaws", flaws},
                 {"alarms", res.alarms}};
  if (!o.out_dir.empty()) {
    std::error_code ec;
    fs::create_directories(o.out_dir, ec);
    if (ec) throw CliError("cannot create " + o.out_dir + ": " + ec.message());
    std::ofstream out(fs::path(o.out_dir) / "replay.json");
    out << report.dump(2) << "\n";
    if (!out) throw CliError("cannot write " + (fs::path(o.out_dir) / "replay.json").string());
  }
  std::cout << "replay of " << dir.string() << " (trial " << info.trial << ", " << sc.mode << "): "
            << res.calls_replayed << " calls answered as recorded, " << res.calls_diverged
            << " by the clock after a divergence; "
            << recorded.size() << " flaw(s) recorded, " << res.records.size() << " replayed: " << same << " the same, "
            << changed << " changed, " << missing << " missing, " << added << " new\n";
  for (const auto& d : res.divergences) std::cout << "  divergence: " << d << "\n";
  for (const auto& u : res.unreplayed) std::cout << "  never asked for: " << u << "\n";
  for (const Json& f : flaws)
    for (const auto& d : f["differences"]) std::cout << "  flaw " << f["id"].get<int>() << ": " << d.get<std::string>() << "\n";
  if (!o.out_dir.empty()) std::cout << "report: " << (fs::path(o.out_dir) / "replay.json").string() << "\n";
  if (!identical) {
    std::cerr << "billetmark: the replay differs from the recording (see above)\n";
    return 3;
  }
  return 0;
}

}  // namespace

void writeSessionJson(const std::string& dir, const SessionInfo& info, const CalibrationOutcome& cal,
                      const std::vector<line::FlawRecord>& records) {
  Json R = Json::array();
  for (int i = 0; i < 3; ++i) R.push_back(exactVec(cal.cam3d_to_manip.R.row(i).transpose()));
  Json meta = {{"format", kFormat},
               {"scenario_file", info.scenario_file},
               {"sets", info.sets},
               {"mode", info.mode},
               {"trial", info.trial},
               {"seed", info.seed},
               {"run_end", {{"t_end_s", info.end.t_end_s}, {"done_at_clock_event", info.end.done_event}}},
               {"calibration",
                {{"R", R},
                 {"t_m", exactVec(cal.cam3d_to_manip.t)},
                 {"rms_mm", cal.rms_mm},
                 {"static_a", {{"origin_m", exactVec(cal.static_a.origin_m)}, {"direction", exactVec(cal.static_a.direction)}}},
                 {"static_b", {{"origin_m", exactVec(cal.static_b.origin_m)}, {"direction", exactVec(cal.static_b.direction)}}},
                 {"static_calibrated", cal.static_calibrated}}},
               {"flaws", Json::array()}};
  for (const auto& r : records) meta["flaws"].push_back(recordJson(r));
  const fs::path path = fs::path(dir) / "session.json";
  std::ofstream out(path);
  out << meta.dump(2) << "\n";
  if (!out) throw CliError("cannot write " + path.string());
}

Command addReplayCommand(CLI::App& app) {
  auto o = std::make_shared<ReplayOptions>();
  app.add_option("--session", o->session, "Session folder written by `billetmark run --record`")
      ->required()
      ->check(CLI::ExistingDirectory);
  app.add_option("--scenario", o->scenario, "Scenario file to use instead of the recorded path")
      ->check(CLI::ExistingFile);
  app.add_option("--set", o->sets,
                 "Change a scenario key for the replay (key.path=value, repeatable), to see what it changes");
  app.add_option("--mode", o->mode, "Relocalization mode (default: the recorded one)");
  app.add_option("--out", o->out_dir, "Write replay.json here");
  return [o] { return replayCommand(*o); };
}

}  // namespace billetmark::app
