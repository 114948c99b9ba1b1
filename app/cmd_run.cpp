// billetmark run / fig9: the line end to end in the twin, through the HAL's sim backend, with
// the calibration found by the procedure of Section 6.1 in the twin.
#include <algorithm>
#include <chrono>
#include <map>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <limits>
#include <sstream>

#include "cli_checks.hpp"
#include "cli_error.hpp"
#include "commands.hpp"
#include "json_out.hpp"
#include "pairs_csv.hpp"
#include "scenarios/config_error.hpp"
#include "scenarios/scenario.hpp"
#include "scenarios/intrinsics_file.hpp"
#include "scenarios/site_file.hpp"
#include "run_support.hpp"
#include "trial.hpp"

namespace billetmark::app {
namespace {

namespace fs = std::filesystem;

Json vecMm(const std::optional<Eigen::Vector3d>& v) {
  if (!v) return nullptr;
  return vec(*v, 1e3, 1e-3);
}

Json flawJson(const FlawResult& f, int trial) {
  Json j;
  j["trial"] = trial;
  j["billet"] = f.billet;
  j["truth"] = {{"id", f.truth.id},
                {"face", sim::toString(f.truth.face)},
                {"across_mm", rounded(f.truth.across_m * 1e3, 1e-3)},
                {"start_mm", rounded(f.truth.start_m * 1e3, 1e-3)},
                {"length_mm", rounded(f.truth.length_m * 1e3, 1e-3)},
                {"width_mm", rounded(f.truth.width_m * 1e3, 1e-3)}};
  if (f.record) {
    const auto& r = *f.record;
    // P_proj and P_sif where the 3D frame shows the start; p_cam the point the calibration takes
    // to the chalk, Eq. 6's moved back along to y_3d = 0 by start_past_plane_mm.
    j["estimate"] = {{"x2d_mm", rounded(r.detection.x2d_mm, 1e-3)},
                     {"start_mm", rounded(r.detection.start_mm, 1e-3)},
                     {"length_mm", rounded(r.detection.length_mm, 1e-3)},
                     {"width_mm", rounded(r.detection.width_mm, 1e-3)},
                     {"p_proj_cam_mm", vecMm(r.p_proj_cam)},
                     {"p_sif_cam_mm", vecMm(r.p_sif_cam)},
                     {"p_cam_mm", vecMm(r.p_cam)}};
    j["method"] = r.method;
    j["fusion_branch"] = r.fusion_branch;
    j["descriptor_distance"] = rounded(r.descriptor_distance, 1e-4);
    // Where the descriptor found the start along the billet from where the encoders put it
    // (+ toward the tail): the tracking's error at the 3D camera, when the match is right.
    j["sif_along_mm"] = r.sif_along_m ? Json(rounded(*r.sif_along_m * 1e3, 1e-3)) : Json(nullptr);
    // How far the start had passed the plane y_3d = 0 at the exposure (+ in the travel
    // direction): where P_proj and the descriptor's window are placed along.
    j["start_past_plane_mm"] = r.start_past_plane_m ? Json(rounded(*r.start_past_plane_m * 1e3, 1e-3)) : Json(nullptr);
    j["has_d2d"] = r.detection.descriptor.has_value();
    if (!r.detection.descriptor) j["d2d_note"] = r.detection.descriptor_note;  // why the 2D side has none
    j["late"] = r.late;
    j["chalk_holder"] = chalkHolderJson(r);
    j["refresh_shift_cam_mm"] = vecMm(r.refresh_shift_cam);
    if (r.refreshes > 0) {
      j["refreshes"] = r.refreshes;
      // Where the arm was sent for this flaw, and from which refresh frame (none: the
      // relocalization's).
      Json sent = Json::array();
      for (const auto& c : r.commanded) {
        Json e = {{"t_s", rounded(c.t_s, 1e-3)}, {"target_manip_mm", vecMm(std::optional<Eigen::Vector3d>(c.target_m))}};
        e["refresh_frame_t_s"] = c.frame_s ? Json(rounded(*c.frame_s, 1e-3)) : Json();
        sent.push_back(e);
      }
      j["targets_sent"] = sent;
    }
    if (r.refresh_turn_deg) j["refresh_twist_turn_deg"] = rounded(*r.refresh_turn_deg, 1e-4);
    if (!r.refresh_note.empty()) j["refresh_note"] = r.refresh_note;
    if (r.x2d_perspective_mm) j["x2d_perspective_mm"] = rounded(*r.x2d_perspective_mm, 1e-4);
    if (r.mt_section_roll_deg) j["mt_section_roll_deg"] = rounded(*r.mt_section_roll_deg, 1e-4);
    if (!r.x2d_note.empty()) j["x2d_note"] = r.x2d_note;
    if (!r.e1_scale_note.empty()) {  // line.e1_scale_from_e2
      j["e1_scale"] = {{"e1_per_e2", rounded(r.e1_per_e2, 1e-6)}, {"note", r.e1_scale_note}};
    }
    Json lat = Json::object();
    for (const auto& l : r.latencies) lat[l.step + "_ms"] = rounded(l.ms, 1e-3);
    j["latencies"] = lat;
  } else {
    j["estimate"] = nullptr;
    j["method"] = nullptr;
  }
  if (f.rejected_as) {
    const pipeline::RejectedLine& l = *f.rejected_as;
    j["rejected_as"] = {{"reason", pipeline::toString(l.reason)},
                        {"x2d_mm", rounded(l.x2d_mm, 1e-3)},
                        {"start_mm", rounded(l.start_mm, 1e-3)},
                        {"length_mm", rounded(l.length_mm, 1e-3)},
                        {"width_mm", rounded(l.width_mm, 1e-3)},
                        {"score", rounded(l.score, 1e-3)},
                        {"pieces", f.rejected_pieces}};
  } else {
    j["rejected_as"] = nullptr;
  }
  j["outcome"] = f.outcome;
  j["reason"] = f.reason;
  j["chalk"] = {{"points", f.chalk_points}, {"missed_steps", f.chalk_missed_steps},
                {"bottomed_out_steps", f.chalk_bottomed_steps}};
  if (f.record) {
    Json t = Json::array();
    for (const auto& p : f.record->targets_m) t.push_back(vec(p, 1e3, 1e-3));
    j["targets_manip_mm"] = t;
    j["t_press_s"] = rounded(f.record->t_press_s, 1e-3);
    j["t_lift_s"] = rounded(f.record->t_lift_s, 1e-3);
  }
  const auto& d = f.deviation;
  auto num = [](double v) { return std::isfinite(v) ? Json(rounded(v * 1e3, 1e-4)) : Json(nullptr); };
  j["mean_abs_dev_mm"] = num(d.mean_abs_dev_m);
  j["mean_dev_mm"] = num(d.mean_dev_m);
  j["max_abs_dev_mm"] = num(d.samples_with_chalk ? d.max_abs_dev_m : std::numeric_limits<double>::quiet_NaN());
  j["covered_fraction"] = rounded(d.covered_fraction, 1e-4);
  j["fully_covered"] = d.fully_covered;
  j["start_offset_mm"] = num(d.start_offset_m);
  j["end_offset_mm"] = num(d.end_offset_m);
  if (f.budget) {
    const DeviationBudget& b = *f.budget;
    Json a;
    for (const BudgetTerm& t : budgetTerms()) a[t.name] = rounded(b.*t.mm, 1e-4);
    a["capture_lateral"] = rounded(b.capture_lateral_mm, 1e-4);
    a["capture_height"] = rounded(b.capture_height_mm, 1e-4);
    a["capture_roll_deg"] = rounded(b.capture_roll_deg, 1e-5);
    j["audit_budget_mm"] = a;
  } else {
    j["audit_budget_mm"] = nullptr;
  }
  return j;
}

/// The deadline at the default gap: highest line speed at which the measured worst-case time
/// from the start at y_3d = 0 to the press still fits in the chalk offset.
double highestSpeed(const Summary& s, double acquisition_s, double chalk_offset_m, double pen_lead_s) {
  double worst_ms = 0.0;
  // Sum of the steps' worst cases of the first 3D frame.
  for (const char* k : {"cloud", "face_extraction", "projection", "descriptor", "fusion"}) {
    auto it = s.latency_ms.find(k);
    if (it != s.latency_ms.end()) worst_ms += *std::max_element(it->second.begin(), it->second.end());
  }
  const double t = acquisition_s + worst_ms * 1e-3 + pen_lead_s;
  return t > 0 ? chalk_offset_m / t : std::numeric_limits<double>::infinity();
}

std::vector<std::string> checkExpect(const scenarios::ScenarioExpect& e, const Summary& s) {
  std::vector<std::string> broken;
  auto frac = [&](int n) { return s.flaws ? static_cast<double>(n) / s.flaws : 0.0; };
  auto fail = [&](const std::string& what) { broken.push_back(what); };
  // No flaw chalked: there is no deviation, and a bound on it is broken by that.
  const std::string none_chalked = ": no flaw was chalked, so there is no deviation to bound";
  if (e.p95_dev_mm_max && !(s.p95_dev_mm <= *e.p95_dev_mm_max)) {
    fail(std::isfinite(s.p95_dev_mm)
             ? "p95_dev_mm " + std::to_string(s.p95_dev_mm) + " > " + std::to_string(*e.p95_dev_mm_max)
             : "p95_dev_mm" + none_chalked);
  }
  if (e.mean_dev_mm_max && !(s.mean_dev_mm <= *e.mean_dev_mm_max)) {
    fail(std::isfinite(s.mean_dev_mm)
             ? "mean_dev_mm " + std::to_string(s.mean_dev_mm) + " > " + std::to_string(*e.mean_dev_mm_max)
             : "mean_dev_mm" + none_chalked);
  }
  if (e.fully_covered_min && frac(s.fully) < *e.fully_covered_min) {
    fail("fully_covered " + std::to_string(frac(s.fully)) + " < " + std::to_string(*e.fully_covered_min));
  }
  if (e.fully_covered_max && frac(s.fully) > *e.fully_covered_max) {
    fail("fully_covered " + std::to_string(frac(s.fully)) + " > " + std::to_string(*e.fully_covered_max));
  }
  if (e.marked_min && frac(s.marked + s.fallback) < *e.marked_min) {
    fail("marked " + std::to_string(frac(s.marked + s.fallback)) + " < " + std::to_string(*e.marked_min));
  }
  if (e.fallback_min && frac(s.fallback) < *e.fallback_min) {
    fail("marked_fallback " + std::to_string(frac(s.fallback)) + " < " + std::to_string(*e.fallback_min));
  }
  if (e.detected_min && frac(s.detected) < *e.detected_min) {
    fail("detected " + std::to_string(frac(s.detected)) + " < " + std::to_string(*e.detected_min));
  }
  if (e.unmarked_max && s.unmarked > *e.unmarked_max) {
    fail("unmarked " + std::to_string(s.unmarked) + " > " + std::to_string(*e.unmarked_max));
  }
  if (e.false_detections_max && s.false_det > *e.false_detections_max) {
    fail("false_detections " + std::to_string(s.false_det) + " > " + std::to_string(*e.false_detections_max));
  }
  if (e.alarms_max && s.alarms > *e.alarms_max) {
    fail("alarms " + std::to_string(s.alarms) + " > " + std::to_string(*e.alarms_max) + " (report.json's alarms)");
  }
  if (e.descriptor_matched_min) {
    int fused = 0, matched = 0;
    for (const auto& [branch, n] : s.branches) {
      fused += n;
      if (branch == "descriptor" || branch == "projection_disagree") matched += n;
    }
    const double share = fused ? static_cast<double>(matched) / fused : 0.0;
    if (fused == 0 && *e.descriptor_matched_min > 0.0) {
      fail("descriptor_matched: no flaw reached Eq. 6 (mode none or projection, or no 3D result)");
    } else if (share < *e.descriptor_matched_min) {
      fail("descriptor_matched " + std::to_string(share) + " < " + std::to_string(*e.descriptor_matched_min) +
           " (" + std::to_string(matched) + " of " + std::to_string(fused) + " flaws at Eq. 6)");
    }
  }
  return broken;
}

void writeFlawsCsv(const fs::path& path, const std::vector<TrialResult>& trials, const std::string& mode,
                   int first_trial) {
  std::ofstream out(path);
  out << "trial,mode,billet,flaw_id,face,truth_across_mm,truth_start_mm,truth_length_mm,truth_width_mm,"
         "x2d_mm,est_start_mm,method,fusion_branch,outcome,reason,mean_abs_dev_mm,max_abs_dev_mm,"
         "covered_fraction,fully_covered,mean_dev_mm";
  // The twin's audit of the signed deviation (empty where there is none: see FlawResult::budget).
  for (const BudgetTerm& t : budgetTerms()) out << ",budget_" << t.name << "_mm";
  out << ",capture_lateral_mm,capture_height_mm,capture_roll_deg\n";
  out << std::fixed << std::setprecision(4);
  for (size_t t = 0; t < trials.size(); ++t) {
    for (const auto& f : trials[t].flaws) {
      std::string reason = f.reason;
      std::replace(reason.begin(), reason.end(), ',', ';');
      std::replace(reason.begin(), reason.end(), '"', '\'');
      out << first_trial + static_cast<int>(t) << "," << mode << "," << f.billet << "," << f.truth.id << "," << sim::toString(f.truth.face) << ","
          << f.truth.across_m * 1e3 << "," << f.truth.start_m * 1e3 << "," << f.truth.length_m * 1e3 << ","
          << f.truth.width_m * 1e3 << ",";
      if (f.record) {
        out << f.record->detection.x2d_mm << "," << f.record->detection.start_mm << "," << f.record->method << ","
            << f.record->fusion_branch;
      } else {
        out << ",,,";
      }
      out << "," << f.outcome << ",\"" << reason << "\",";
      if (std::isfinite(f.deviation.mean_abs_dev_m)) out << f.deviation.mean_abs_dev_m * 1e3;
      out << ",";
      if (f.deviation.samples_with_chalk) out << f.deviation.max_abs_dev_m * 1e3;
      out << "," << f.deviation.covered_fraction << "," << (f.deviation.fully_covered ? 1 : 0) << ",";
      if (std::isfinite(f.deviation.mean_dev_m)) out << f.deviation.mean_dev_m * 1e3;
      if (f.budget) {
        const DeviationBudget& b = *f.budget;
        for (const BudgetTerm& bt : budgetTerms()) out << "," << b.*bt.mm;
        out << "," << b.capture_lateral_mm << "," << b.capture_height_mm << "," << std::setprecision(5)
            << b.capture_roll_deg << std::setprecision(4);
      } else {
        for (size_t i = 0; i < budgetTerms().size() + 3; ++i) out << ",";
      }
      out << "\n";
    }
  }
}

struct RunOptions {
  std::string scenario;
  std::vector<std::string> sets;
  int trials = 0;
  int first_trial = 0;
  std::string out_dir;
  std::string mode;
  int sample_every = 10;
  double samples_max_mb = 100.0;
  int jobs = 0;
  std::string site;
  std::string record;
};

int runCommand(const RunOptions& o) {
  if (!std::isfinite(o.samples_max_mb) || o.samples_max_mb < 0 || o.samples_max_mb > 1.0e9)
    throw CliError("--samples-max-mb: must be a number of MB from 0 (no limit) to 1e9");
  scenarios::Scenario sc = scenarios::loadScenario(o.scenario, o.sets);
  if (!o.mode.empty()) {
    line::RelocMode m;
    if (!line::parseRelocMode(o.mode, m)) throw CliError("--mode: unknown mode " + o.mode);
    sc.mode = o.mode;
  }
  const int trials = o.trials > 0 ? o.trials : sc.trials;
  const fs::path dir(o.out_dir);
  std::error_code ec;
  TrialSpec spec = scenarioTrialSpec(sc);
  const std::string err = spec.validate();
  if (!err.empty()) throw CliError(sc.origin + ": " + err);
  if (!o.record.empty() && fs::exists(fs::path(o.record) / "session.json"))
    throw CliError("--record: " + o.record + " already holds a session (choose a new folder)");
  if (!o.site.empty()) {
    spec.site = scenarios::loadSiteFile(o.site);
    // Every device is made once here, so that a wrong site file stops before any trial runs.
    hal::SimLine probe(spec.line, sc.seed);
    hal::AssembledDevices devices;
    const std::string site_err = hal::builtinRegistry().assemble(spec.site, &probe, devices);
    if (!site_err.empty()) throw CliError(site_err);
    // A trial is the twin's billets: a plant device would watch or move something else.
    for (hal::Role r : hal::kAllRoles) {
      const hal::DeviceChoice& c = spec.site.choice(r);
      if (c.backend != "sim")
        throw CliError((c.where.empty() ? o.site : c.where) + ": devices." + hal::toString(r) + " is " + c.backend +
                       ": run drives the twin, whose devices are all sim (check plant devices with "
                       "`billetmark devices --site " + o.site + "`, run the line on them with `billetmark line`)");
    }
  }
  // The output folder once the scenario, the recording's folder and the site are known good: a
  // refused command leaves nothing behind.
  fs::create_directories(dir, ec);
  if (ec) throw CliError("cannot create " + dir.string() + ": " + ec.message());
  const CalibrationOutcome cal = calibrateInTwin(spec.line, spec.controller.chalk_offset_m, sc.seed,
                                                 scenarioCalibration(sc));
  if (!cal.error.empty()) throw CliError(cal.error);
  Progress progress(trials);  // from here: its ETA is the trials' own
  // What the calibration procedure measured, in the files `billetmark calibrate` reads: the way
  // a commissioning engineer calibrates the plant, tried on the twin.
  writePairsCsv((dir / "calibration_pairs.csv").string(), cal.pairs,
                "3D camera -> manipulator pairs of the calibration in the twin (Section 6.1): p the robot's contact\n"
                "point, q the chalk dot found in the 3D frame. `billetmark calibrate --pairs` fits them.");
  writeMtPairsCsv((dir / "calibration_mt_pairs.csv").string(), cal.mt_pairs,
                  "Static 2D camera -> manipulator pairs of the calibration in the twin: each dot's x_2d in its face's\n"
                  "MT camera and the robot's contact point. `billetmark calibrate --mt-pairs` fits them.");
  // Sample frames of the first trial, for people to look at.
  fs::create_directories(dir / "samples", ec);
  TrialSpec first = spec;
  first.controller.sample_dir = o.sample_every > 0 ? (dir / "samples").string() : std::string();
  first.controller.sample_every = o.sample_every;
  // (0 is no limit: a budget above 0 is at least a byte.)
  first.controller.sample_budget_bytes =
      o.samples_max_mb > 0.0 ? std::max<std::uint64_t>(1, static_cast<std::uint64_t>(std::llround(o.samples_max_mb * 1048576.0))) : 0;
  first.scene_vtm = (dir / "scene.vtm").string();
  // The session holds the recorded device calls and what `replay` needs to rebuild the
  // controller: the scenario as given, the calibration found, and what the controller reported.
  first.record_dir = o.record;
  std::vector<TrialResult> results = runParallel<TrialResult>(
      trials, o.jobs,
      [&](int i) {
        TrialSpec t = i == 0 ? first : spec;
        if (progress.on()) t.on_progress = [&progress, &sc, i](double f) { progress.partial(i, f, sc.mode); };
        return runTrial(t, cal, sc.seed * 1000 + static_cast<std::uint64_t>(o.first_trial + i));
      },
      [&](int i, const TrialResult&) { progress.finished(i, sc.mode); });
  for (size_t i = 0; i < results.size(); ++i)
    if (!results[i].error.empty()) throw CliError("trial " + std::to_string(o.first_trial + static_cast<int>(i)) + ": " + results[i].error);
  if (!o.record.empty()) {
    SessionInfo info;
    info.scenario_file = fs::absolute(o.scenario).string();
    info.sets = o.sets;
    info.mode = sc.mode;
    info.trial = o.first_trial;
    info.seed = sc.seed * 1000 + static_cast<std::uint64_t>(o.first_trial);
    info.end = {results.front().record_t_end_s, results.front().record_done_event};
    writeSessionJson(o.record, info, cal, results.front().records);
    std::cout << "session of trial " << o.first_trial << " recorded: " << o.record
              << " (play it back with `billetmark replay --session " << o.record << "`)\n";
  }
  // The 3D frames among the samples get their intrinsics beside them, so that `billetmark
  // locate --cloud samples/c3_..._z16.png` reads them as clouds.
  if (o.sample_every > 0) {
    scenarios::DepthIntrinsicsFile k;
    const auto& ci = spec.line.camera3d.intrinsics;
    k.intrinsics = {ci.fx_px, ci.fy_px, ci.cx_px, ci.cy_px};
    k.width = ci.width;
    k.height = ci.height;
    k.depth_scale_m = spec.line.camera3d.depth_scale_m;
    for (const auto& e : fs::directory_iterator(dir / "samples", ec)) {
      const std::string n = e.path().filename().string();
      if (n.rfind("c3_", 0) == 0 && n.size() > 8 && n.substr(n.size() - 8) == "_z16.png") {
        scenarios::saveDepthIntrinsicsFile(fs::path(e.path()).replace_extension(".yaml").string(), k);
      }
    }
  }
  const Summary s = summarize(results);
  Json report;
  report["scenario"] = sc.name;
  report["scenario_file"] = sc.origin;
  report["sets"] = o.sets;  // the overrides on the command line, in order: with the file, the run
  report["seed"] = sc.seed;
  report["first_trial"] = o.first_trial;
  report["mode"] = sc.mode;
  report["line_speed_m_s"] = sc.speed_m_s;
  {
    Json devs = Json::object();
    for (hal::Role r : hal::kAllRoles) devs[hal::toString(r)] = spec.site.choice(r).backend;
    report["site"] = {{"name", spec.site.name}, {"file", spec.site.origin}, {"clock", spec.site.clock},
                      {"devices", devs}};
  }
  report["calibration"] = calibrationJson(cal);
  report["flaws"] = Json::array();
  for (size_t t = 0; t < results.size(); ++t)
    for (const auto& f : results[t].flaws) report["flaws"].push_back(flawJson(f, o.first_trial + static_cast<int>(t)));
  report["false_detections"] = Json::array();
  for (size_t t = 0; t < results.size(); ++t)
    for (const auto& r : results[t].false_detections)
      report["false_detections"].push_back({{"trial", o.first_trial + static_cast<int>(t)}, {"billet", r.billet},
                                            {"face", pipeline::toString(r.detection.face)},
                                            {"x2d_mm", rounded(r.detection.x2d_mm, 1e-3)},
                                            {"start_mm", rounded(r.detection.start_mm, 1e-3)},
                                            {"length_mm", rounded(r.detection.length_mm, 1e-3)},
                                            {"width_mm", rounded(r.detection.width_mm, 1e-3)},
                                            {"score", rounded(r.detection.score, 1e-3)},
                                            {"outcome", line::toString(r.outcome)}, {"reason", r.reason}});
  Json sum = summaryJson(s, trials);
  sum["highest_line_speed_m_s"] =
      rounded(highestSpeed(s, spec.line.acquisition_s, spec.controller.chalk_offset_m, spec.controller.pen_lead_s), 1e-3);
  double wall = 0, rss = 0, sim_t = 0, render_s = 0;
  for (const auto& r : results) {
    wall += r.wall_s;
    rss = std::max(rss, r.peak_rss_mb);
    sim_t += r.sim_time_s;
    render_s += r.render_s;
  }
  sum["trial_wall_s_mean"] = rounded(wall / trials, 1e-3);
  sum["render_s_mean"] = rounded(render_s / trials, 1e-3);
  sum["sim_time_s_mean"] = rounded(sim_t / trials, 1e-3);
  sum["peak_rss_mb"] = rounded(rss, 0.1);
  const auto broken = checkExpect(sc.expect, s);
  sum["expect_broken"] = broken;
  report["summary"] = sum;
  Json alarms = Json::array();
  for (size_t t = 0; t < results.size(); ++t)
    for (const auto& a : results[t].alarms) alarms.push_back("trial " + std::to_string(o.first_trial + static_cast<int>(t)) + ": " + a);
  report["alarms"] = alarms;
  Json strokes = Json::array();
  for (size_t t = 0; t < results.size(); ++t)
    for (const auto& st : results[t].strokes)
      strokes.push_back({{"trial", o.first_trial + static_cast<int>(t)}, {"billet", st.billet}, {"start_s", rounded(st.start_s, 1e-3)},
                         {"end_s", rounded(st.end_s, 1e-3)}, {"points", st.points},
                         {"touching_steps", st.touching_steps}, {"missed_steps", st.missed_steps},
                         {"bottomed_out_steps", st.bottomed_out_steps}});
  report["chalk_strokes"] = strokes;
  {
    const line::SampleLog& l = results.front().samples;
    report["samples"] = {{"every", o.sample_every}, {"max_mb", o.samples_max_mb}, {"files", l.written},
                         {"mb", rounded(l.bytes / (1024.0 * 1024.0), 0.1)}, {"frames_skipped", l.skipped},
                         {"note", l.note}};
    if (!l.note.empty()) std::cerr << "billetmark: samples/: " << l.note << "; " << l.skipped << " frames not written\n";
  }
  std::ofstream(dir / "report.json") << report.dump(2) << "\n";
  writeFlawsCsv(dir / "flaws.csv", results, sc.mode, o.first_trial);
  // The deviation of each flaw, as a plot.
  {
    std::ofstream dat(dir / "deviation.dat");
    int i = 0;
    for (const auto& r : results)
      for (const auto& f : r.flaws) {
        dat << i++ << " " << (std::isfinite(f.deviation.mean_abs_dev_m) ? f.deviation.mean_abs_dev_m * 1e3 : -1)
            << " " << (f.deviation.samples_with_chalk ? f.deviation.max_abs_dev_m * 1e3 : -1) << " "
            << f.deviation.covered_fraction << "\n";
      }
    std::ofstream gp(dir / "deviation.gp");
    // noenhanced: a scenario's name is text ("billet_ends"), not a subscript.
    gp << "set terminal pngcairo noenhanced size 1000,500 font 'Sans,11'\nset output '" << (dir / "deviation.png").string()
       << "'\nset title 'Scenario " << sc.name << " (" << sc.mode << "): centre-line deviation per flaw'\n"
       << "set xlabel 'flaw'\nset ylabel '|d| (mm)'\nset grid\nset yrange [0:*]\nset offsets 0.5, 0.5, 0, 0\nset xtics " << std::max(1, i / 20) << "\n"
       << "plot '" << (dir / "deviation.dat").string() << "' using 1:($2<0?NaN:$2) with points pt 7 ps 1.2 title 'mean |d|', "
       << "'' using 1:($3<0?NaN:$3) with points pt 2 ps 1.2 title 'max |d|'\n";
  }
  if (s.detected > 0 && std::isfinite(s.mean_dev_mm)) gnuplot((dir / "deviation.gp").string());
  std::cout << "scenario " << sc.name << " (" << sc.mode << "), " << trials << " trial(s), " << s.flaws << " flaw(s): "
            << s.marked << " marked, " << s.fallback << " marked_fallback, " << s.unmarked << " unmarked; "
            << s.fully << " fully covered; " << std::fixed << std::setprecision(3);
  if (std::isfinite(s.mean_dev_mm))
    std::cout << "mean |d| " << s.mean_dev_mm << " mm, p95 " << s.p95_dev_mm
              << " mm, max " << s.max_dev_mm << " mm\n";
  else
    std::cout << "no flaw chalked, no deviation\n";
  if (s.detected < s.flaws) {
    std::cout << (s.flaws - s.detected) << " flaw(s) not detected by the 2D cameras";
    if (s.missed_rejected > 0)
      std::cout << ", " << s.missed_rejected << " of them where the detector rejected a candidate line (rejected_as in the report)";
    std::cout << "\n";
  }
  if (s.along.matches > 0) std::cout << descriptorAlongLine(s.along) << "\n";
  std::cout << "calibration in the twin: " << cal.points << " dots at " << cal.placements << " placements, RMS "
            << cal.rms_mm << " mm\n";
  if (!s.budgets.empty()) {
    std::cout << "where the signed deviation came from (twin audit, mean +- sd, mm):\n";
    for (const auto& [face, v] : s.budgets) std::cout << "  " << budgetLine(face, v) << "\n";
  }
  std::cout << "report: " << (dir / "report.json").string() << "\n";
  if (!broken.empty()) {
    for (const auto& b : broken) std::cerr << "billetmark: expect broken: " << sc.name << ": " << b << "\n";
    return 3;
  }
  return 0;
}

struct Fig9Options {
  std::string scenario;
  std::vector<std::string> sets;
  int trials = 10;
  int jobs = 0;
  std::string out_dir;
};

int fig9Command(const Fig9Options& o) {
  scenarios::Scenario sc = scenarios::loadScenario(o.scenario, o.sets);
  const fs::path dir(o.out_dir);
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw CliError("cannot create " + dir.string() + ": " + ec.message());
  TrialSpec base = scenarioTrialSpec(sc);
  base.random_flaws = 1;
  const std::string err = base.validate();
  if (!err.empty()) throw CliError(sc.origin + ": " + err);
  Progress progress(2 * o.trials);
  const CalibrationOutcome cal = calibrateInTwin(base.line, base.controller.chalk_offset_m, sc.seed,
                                                 scenarioCalibration(sc));
  if (!cal.error.empty()) throw CliError(cal.error);
  // One flaw per trial, faces alternating A, B; the same seed with and without relocalization.
  // Job 2i is trial i with relocalization, 2i + 1 the same trial without.
  int done = 0;
  const std::vector<TrialResult> all = runParallel<TrialResult>(
      2 * o.trials, o.jobs,
      [&](int job) {
        const int i = job / 2;
        TrialSpec t = base;
        t.face_mode = i % 2 == 0 ? 1 : 2;
        t.controller.mode = job % 2 == 0 ? line::RelocMode::kFused : line::RelocMode::kNone;
        return runTrial(t, cal, sc.seed * 1000 + static_cast<std::uint64_t>(i));
      },
      [&](int job, const TrialResult&) {
        progress.update(++done, job % 2 == 0 ? "with relocalization" : "without relocalization");
      });
  std::vector<TrialResult> with, without;
  for (int job = 0; job < 2 * o.trials; ++job) {
    const TrialResult& r = all[static_cast<size_t>(job)];
    if (!r.error.empty()) throw CliError("trial " + std::to_string(job / 2) + ": " + r.error);
    (job % 2 == 0 ? with : without).push_back(r);
  }
  {
    std::ofstream csv(dir / "fig9.csv");
    csv << "trial,face,length_mm,width_mm,with_reloc_mean_dev_mm,with_reloc_max_dev_mm,with_reloc_covered_fraction,"
           "with_reloc_fully_covered,without_reloc_mean_dev_mm,without_reloc_max_dev_mm,"
           "without_reloc_covered_fraction,without_reloc_fully_covered,with_reloc_outcome,"
           "without_reloc_outcome,with_reloc_reason,without_reloc_reason\n";
    csv << std::fixed << std::setprecision(4);
    for (int i = 0; i < o.trials; ++i) {
      const auto& fa = with[static_cast<size_t>(i)].flaws.at(0);
      const auto& fb = without[static_cast<size_t>(i)].flaws.at(0);
      auto dev = [](const FlawResult& f, bool max) {
        const double v = max ? (f.deviation.samples_with_chalk ? f.deviation.max_abs_dev_m : NAN) : f.deviation.mean_abs_dev_m;
        return std::isfinite(v) ? v * 1e3 : NAN;
      };
      csv << i + 1 << "," << sim::toString(fa.truth.face) << "," << fa.truth.length_m * 1e3 << ","
          << fa.truth.width_m * 1e3 << "," << dev(fa, false) << ","
          << dev(fa, true) << "," << fa.deviation.covered_fraction << "," << (fa.deviation.fully_covered ? 1 : 0) << ","
          << dev(fb, false) << "," << dev(fb, true) << "," << fb.deviation.covered_fraction << ","
          << (fb.deviation.fully_covered ? 1 : 0) << "," << fa.outcome << "," << fb.outcome << ",\""
          << csvText(fa.reason) << "\",\"" << csvText(fb.reason) << "\"\n";
    }
  }
  // Each trial's flaw is fully covered where |d| + width / 2 <= chalk width / 2: the dash over
  // its bar marks that bound for its own flaw's width. The axis reaches the largest |d|.
  const double chalk_mm = base.line.twin.manipulator.chalk_width_m * 1e3;
  double top_mm = chalk_mm * 0.5 + 1.0;
  for (const auto* set : {&with, &without})
    for (const TrialResult& r : *set) {
      const FlawResult& f = r.flaws.at(0);
      if (f.deviation.samples_with_chalk && std::isfinite(f.deviation.max_abs_dev_m))
        top_mm = std::max(top_mm, std::ceil(f.deviation.max_abs_dev_m * 1e3 * 1.1 + 0.5));
    }
  auto mmLabel = [](double v) {
    std::ostringstream s;
    s << std::defaultfloat << std::setprecision(3) << v;
    return s.str();
  };
  const std::string bound_title = "covered across below this: " + mmLabel(chalk_mm * 0.5) + " mm - flaw width/2 (" +
                                  mmLabel(chalk_mm) + " mm chalk)";
  for (const char* term : {"png", "svg"}) {
    std::ofstream gp(dir / (std::string("fig9_") + term + ".gp"));
    if (std::string(term) == "png") {
      gp << "set terminal pngcairo size 1400,600 font 'Sans,12'\n";
    } else {
      gp << "set terminal svg size 1400,600 font 'Sans,12'\n";
    }
    // Columns: 1 trial, 4 width, 5-8 with (mean, max, covered fraction, fully), 9-12 without,
    // 13-14 the outcomes.
    const std::string csv_path = (dir / "fig9.csv").string();
    auto panel = [&](const char* title, int mean_col, const char* dark, const char* light, int outcome_col) {
      gp << "set title '" << title << "'\n"
         << "plot '" << csv_path << "' every ::1 using 1:" << mean_col + 1 << " with points pt 2 ps 1.5 lc rgb '" << dark
         << "' title 'max |d|', "
         << "'' every ::1 using 1:" << mean_col << " with boxes lc rgb '" << light << "' title 'mean |d|', "
         << "'' every ::1 using 1:(0.15):(label(stringcolumn(" << outcome_col << "), $" << mean_col + 3 << ", $"
         << mean_col + 2 << ")) with labels rotate left font ',10' notitle, "
         << "'' every ::1 using ($1 - 0.3):(max0(" << chalk_mm * 0.5 << " - $4 / 2)):(0.6):(0) with vectors nohead dt 2 lw 1.5 "
         << "lc rgb 'black' title \"" << bound_title << "\"\n";
    };
    gp << "set output '" << (dir / (std::string("fig9.") + term)).string() << "'\n"
       << "set datafile separator ','\nset key top right\nset grid ytics\n"
       << "set multiplot layout 1,2 title 'Centre-line deviation between flaw and chalk line, " << o.trials
       << " trials (faces alternating A, B), same seeds'\n"
       << "set xlabel 'trial'\nset ylabel 'deviation |d| (mm)'\nset xrange [0.3:" << o.trials + 0.7 << "]\nset xtics 1\n"
       << "set style fill solid 0.6\nset boxwidth 0.35\n"
       << "set yrange [0:" << top_mm << "]\n"
       << "label(out, full, frac) = out eq 'unmarked' ? 'unmarked' : (full > 0 ? 'covered' : sprintf('%.0f%% covered', 100 * frac))\n"
       << "max0(v) = v > 0 ? v : 0\n";
    panel("(a) without relocalization: static 2D-camera calibration + encoder", 9, "#aa0000", "#dd6655", 14);
    panel(base.controller.fusion.along_from_descriptor
              ? "(b) with the 3D camera relocalization (Eq. 6 across the billet, P_sif's place along)"
              : "(b) with the 3D camera relocalization (Eq. 6)",
          5, "#003399", "#5588dd", 13);
    gp << "unset multiplot\n";
  }
  gnuplot((dir / "fig9_png.gp").string());
  gnuplot((dir / "fig9_svg.gp").string());
  const Summary sw = summarize(with), sn = summarize(without);
  auto block = [&](const Summary& s) {
    auto num = [](double v) { return std::isfinite(v) ? Json(rounded(v, 1e-4)) : Json(nullptr); };
    return Json{{"mean_dev_mm", num(s.mean_dev_mm)}, {"p95_dev_mm", num(s.p95_dev_mm)},
                {"max_dev_mm", num(s.max_dev_mm)}, {"fully_covered", s.fully}, {"trials", o.trials},
                {"marked", s.marked}, {"marked_fallback", s.fallback}, {"unmarked", s.unmarked}};
  };
  Json summary;
  summary["scenario"] = sc.name;
  summary["scenario_file"] = sc.origin;
  summary["sets"] = o.sets;
  summary["seed"] = sc.seed;
  summary["calibration"] = calibrationJson(cal);
  summary["summary"] = {{"with_reloc", block(sw)}, {"without_reloc", block(sn)}};
  std::ofstream(dir / "summary.json") << summary.dump(2) << "\n";
  std::cout << std::fixed << std::setprecision(2) << "Fig. 9, " << o.trials << " trials:\n"
            << "  with relocalization:    mean |d| " << sw.mean_dev_mm << " mm, p95 " << sw.p95_dev_mm << " mm, max "
            << sw.max_dev_mm << " mm, fully covered " << sw.fully << "/" << o.trials << "\n"
            << "  without relocalization: mean |d| " << sn.mean_dev_mm << " mm, p95 " << sn.p95_dev_mm << " mm, max "
            << sn.max_dev_mm << " mm, fully covered " << sn.fully << "/" << o.trials << "\n"
            << "figure: " << (dir / "fig9.png").string() << " (and .svg), data: " << (dir / "fig9.csv").string() << "\n";
  return 0;
}

}  // namespace

Command addRunCommand(CLI::App& app) {
  auto o = std::make_shared<RunOptions>();
  app.add_option("--scenario", o->scenario, "Scenario YAML file")->required()->check(CLI::ExistingFile);
  app.add_option("--set", o->sets, "Override a scenario key: key.path=value (repeatable)");
  app.add_option("--trials", o->trials, "Number of trials (0, the default: the scenario's)")->check(numberFrom0(true));
  app.add_option("--first-trial", o->first_trial,
                 "Index of the first trial (its seed is that trial's in a longer run: --first-trial 3 --trials 1 "
                 "repeats trial 3 alone, with its sample frames and scene)")
      ->check(numberFrom0(true))->capture_default_str();
  app.add_option("--mode", o->mode, "Relocalization mode: none, projection, descriptor, fused, line");
  app.add_option("--samples-every", o->sample_every,
                 "Write every N-th 2D frame and every 3D frame of the first trial to OUT/samples (0: none)")
      ->capture_default_str();
  app.add_option("--samples-max-mb", o->samples_max_mb,
                 "The samples' budget on disk, MB, half for the 2D frames and half for the 3D ones (0: no limit); the report says what was not written")
      ->capture_default_str();
  app.add_option("--jobs", o->jobs, "Trials run at once (0: one more than the cores)")->capture_default_str();
  app.add_option("--site", o->site, "Site file: the backend of each device (default: every device sim)")
      ->check(CLI::ExistingFile);
  app.add_option("--out", o->out_dir, "Output directory")->required();
  app.add_option("--record", o->record,
                 "Record the first trial's device calls and frames into this new folder, for `billetmark replay`");
  return [o] { return runCommand(*o); };
}

Command addFig9Command(CLI::App& app) {
  auto o = std::make_shared<Fig9Options>();
  app.add_option("--scenario", o->scenario, "Scenario YAML file")
      ->default_val(std::string(BILLETMARK_SCENARIO_DIR) + "/fig9.yaml")
      ->check(CLI::ExistingFile);
  app.add_option("--set", o->sets, "Override a scenario key: key.path=value (repeatable)");
  app.add_option("--trials", o->trials, "Number of trials")->check(numberFrom0(false))->capture_default_str();
  app.add_option("--jobs", o->jobs, "Trials run at once (0: one more than the cores)")->capture_default_str();
  app.add_option("--out", o->out_dir, "Output directory")->required();
  return [o] { return fig9Command(*o); };
}

}  // namespace billetmark::app
