// billetmark calibrate: the ICP solve of Section 5.2 / 6.1 (Algorithm 3) on point pairs.
#include <algorithm>
#include <chrono>
#include <ctime>
#include <iomanip>
#include <iostream>
#include <cmath>
#include <memory>
#include <optional>
#include <sstream>

#include "cli_checks.hpp"
#include "cli_error.hpp"
#include "commands.hpp"
#include "json_out.hpp"
#include "pairs_csv.hpp"
#include "pipeline/calibration.hpp"
#include "scenarios/calibration_file.hpp"

namespace billetmark::app {

namespace {

struct CalibrateOptions {
  std::string pairs_path;
  std::string out_path;
  bool json = false;
  bool drop_outliers = false;
  bool keep_outliers = false;
  double outlier_min_mm = 30.0;
  double outlier_factor = 4.0;
  std::string mt_pairs_path;
  double static_scale_tolerance = 0.1;
};

/// The static 2D calibration of both faces from the --mt-pairs file; refused by name when a face
/// has too few pairs or a fit that a rigid face cannot give.
/// The marks' contact points are slid along the travel onto the chalk's plane, which the 3D
/// calibration T gives (pipeline::ontoChalkPlane): the robot may make them anywhere along the
/// resting billet, and the chalk meets every flaw on that plane.
scenarios::CalibrationFile::Static2d fitStatic2d(const CalibrateOptions& o, const pipeline::RigidTransform& T, Json& j) {
  const std::vector<pipeline::StaticPair> pairs = readMtPairsCsv(o.mt_pairs_path);
  scenarios::CalibrationFile::Static2d s2;
  s2.source = o.mt_pairs_path;
  Json js;
  js["pairs_file"] = o.mt_pairs_path;
  for (const pipeline::Face face : {pipeline::Face::kA, pipeline::Face::kB}) {
    const std::string name = pipeline::toString(face);
    std::vector<double> xs;
    std::vector<Eigen::Vector3d> ps;
    std::vector<int> ids;
    Json along = Json::array();
    for (const auto& p : pairs) {
      if (p.face != face) continue;
      double a = 0.0;
      xs.push_back(p.x2d_m);
      ps.push_back(pipeline::ontoChalkPlane(T, p.p_manip_m, &a));
      ids.push_back(p.id);
      along.push_back(rounded(a * 1e3));
    }
    const pipeline::StaticLineFit fit = pipeline::fitStaticLine(xs, ps);
    if (!fit.ok()) throw CliError(o.mt_pairs_path + ": face " + name + ": " + fit.message);
    const double scale = fit.direction.norm();
    if (std::abs(scale - 1.0) > o.static_scale_tolerance) {
      std::ostringstream why;
      why << o.mt_pairs_path << ": face " << name << ": the fit moves " << std::fixed << std::setprecision(3) << scale
          << " mm in the manipulator's frame per mm of x_2d; a rigid face gives 1 (within "
          << o.static_scale_tolerance << "): check the pairs' faces and units";
      throw CliError(why.str());
    }
    scenarios::CalibrationFile::StaticFace& sf = face == pipeline::Face::kA ? s2.a : s2.b;
    sf.origin_m = fit.origin_m;
    sf.direction = fit.direction;
    sf.rms_m = fit.rms_m;
    sf.pairs = static_cast<int>(xs.size());
    Json res = Json::array();
    for (double r : fit.residuals_m) res.push_back(rounded(r * 1e3));
    js[name] = {{"origin_mm", vec(fit.origin_m, 1e3)},
                {"direction", vec(fit.direction, 1.0, 1e-6)},
                {"scale", rounded(scale, 1e-6)},
                {"rms_mm", rounded(fit.rms_m * 1e3)},
                {"x2d_span_mm", rounded(fit.x_span_m * 1e3)},
                {"pairs", ids},
                {"along_from_chalk_plane_mm", along},
                {"residuals_mm", res}};
  }
  j["static_2d"] = js;
  return s2;
}

std::string utcNow() {
  const std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  std::tm tm{};
  gmtime_r(&now, &tm);
  std::ostringstream os;
  os << std::put_time(&tm, "%Y-%m-%dT%H:%M:%SZ");
  return os.str();
}

Json fitJson(const pipeline::RigidFit& fit, const std::vector<int>& ids) {
  Json j;
  j["R"] = mat(fit.T_manip_cam3d.R);
  j["t_mm"] = vec(fit.T_manip_cam3d.t, 1e3);
  j["rms_mm"] = rounded(fit.rms_m * 1e3);
  j["pairs"] = ids;
  Json res = Json::array();
  for (double r : fit.residuals_m) res.push_back(rounded(r * 1e3));
  j["residuals_mm"] = res;
  return j;
}

int run(const CalibrateOptions& o) {
  const std::vector<pipeline::PointPair> pairs = readPairsCsv(o.pairs_path);
  pipeline::CalibrationConfig config;
  config.outlier_min_residual_m = o.outlier_min_mm * 1e-3;
  config.outlier_factor = o.outlier_factor;
  if (const std::string why = config.validate(); !why.empty()) throw CliError("calibrate: " + why);

  const pipeline::CalibrationResult result = pipeline::calibrate(pairs, config, o.drop_outliers);
  if (!result.all_pairs.ok())
    throw CliError(o.pairs_path + ": cannot calibrate: " + result.all_pairs.message);
  const bool dropped = o.drop_outliers && !result.outliers.empty();
  if (dropped && (!result.without_outliers || !result.without_outliers->ok()))
    throw CliError(o.pairs_path + ": the refit without the outliers failed: " +
                   (result.without_outliers ? result.without_outliers->message : "not computed"));
  const pipeline::RigidFit& final_fit = dropped ? *result.without_outliers : result.all_pairs;
  const pipeline::RigidTransform& T = final_fit.T_manip_cam3d;
  Json static_json;
  std::optional<scenarios::CalibrationFile::Static2d> static_2d;
  if (!o.mt_pairs_path.empty()) static_2d = fitStatic2d(o, T, static_json);
  Json j;

  // Residual of every input pair, in input order, against the transform that is kept.
  std::vector<double> residuals;
  std::vector<int> all_ids;
  for (const auto& p : pairs) {
    residuals.push_back((p.p_manip_m - T.apply(p.q_cam_m)).norm());
    all_ids.push_back(p.id);
  }

  j["pairs_file"] = o.pairs_path;
  j["pair_count"] = pairs.size();
  j["R"] = mat(T.R);
  j["t_mm"] = vec(T.t, 1e3);
  j["rms_mm"] = rounded(final_fit.rms_m * 1e3);
  Json res = Json::array();
  for (double r : residuals) res.push_back(rounded(r * 1e3));
  j["residuals_mm"] = res;
  Json outliers = Json::array(), details = Json::array();
  for (const auto& f : result.outliers) {
    outliers.push_back(f.id);
    details.push_back({{"k", f.id},
                       {"loo_residual_mm", rounded(f.loo_residual_m * 1e3)},
                       {"loo_rms_mm", rounded(f.loo_rms_m * 1e3)}});
  }
  j["outliers"] = outliers;
  j["outlier_details"] = details;
  j["used_pairs"] = result.used_ids;
  j["dropped_outliers"] = dropped;
  j["fits"]["all_pairs"] = fitJson(result.all_pairs, all_ids);
  if (dropped) j["fits"]["without_outliers"] = fitJson(*result.without_outliers, result.used_ids);
  if (static_2d) j["static_2d"] = static_json["static_2d"];

  const bool refuse = !result.outliers.empty() && !o.drop_outliers && !o.keep_outliers;
  if (!o.out_path.empty() && !refuse) {
    scenarios::CalibrationFile file;
    file.T_manip_cam3d = T;
    file.created_utc = utcNow();
    file.source = o.pairs_path;
    file.pair_count = static_cast<int>(pairs.size());
    file.used_ids = result.used_ids;
    file.rms_m = final_fit.rms_m;
    file.residuals_m = final_fit.residuals_m;
    for (const auto& f : result.outliers) file.outliers.push_back({f.id, f.loo_residual_m});
    file.static_2d = static_2d;
    scenarios::saveCalibrationFile(o.out_path, file);
    j["calibration_file"] = o.out_path;
  }

  if (o.json) {
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << std::fixed << std::setprecision(3);
    std::cout << "pairs: " << pairs.size() << " from " << o.pairs_path << "\n";
    for (const auto& f : result.outliers)
      std::cout << "outlier: pair " << f.id << " misses the fit of the others by "
                << f.loo_residual_m * 1e3 << " mm (their RMS " << f.loo_rms_m * 1e3 << " mm)\n";
    if (dropped) {
      std::cout << "all pairs:       RMS " << result.all_pairs.rms_m * 1e3 << " mm\n";
      std::cout << "without outliers: RMS " << final_fit.rms_m * 1e3 << " mm (pairs";
      for (int id : result.used_ids) std::cout << " " << id;
      std::cout << ")\n";
    } else {
      std::cout << "RMS: " << final_fit.rms_m * 1e3 << " mm\n";
    }
    std::cout << std::setprecision(6) << "R:\n";
    for (int i = 0; i < 3; ++i)
      std::cout << "  [" << T.R(i, 0) << ", " << T.R(i, 1) << ", " << T.R(i, 2) << "]\n";
    std::cout << std::setprecision(3) << "t_mm: [" << T.t.x() * 1e3 << ", " << T.t.y() * 1e3
              << ", " << T.t.z() * 1e3 << "]\n";
    std::cout << "residuals_mm:";
    for (std::size_t i = 0; i < residuals.size(); ++i)
      std::cout << " " << pairs[i].id << ":" << residuals[i] * 1e3;
    std::cout << "\n";
    if (static_2d) {
      std::cout << "static 2D calibration (" << o.mt_pairs_path << "):\n";
      for (const char* face : {"A", "B"}) {
        const Json& f = j["static_2d"][face];
        double lo = 1e300, hi = -1e300;
        for (const auto& a : f["along_from_chalk_plane_mm"]) {
          lo = std::min(lo, a.get<double>());
          hi = std::max(hi, a.get<double>());
        }
        std::cout << "  face " << face << ": " << f["pairs"].size() << " pairs over " << f["x2d_span_mm"].get<double>()
                  << " mm of x_2d (marks " << std::setprecision(0) << lo << " to " << hi
                  << " mm along from the chalk's plane, slid onto it), RMS " << std::setprecision(3)
                  << f["rms_mm"].get<double>() << " mm, scale " << std::setprecision(4) << f["scale"].get<double>()
                  << std::setprecision(3) << ", residuals_mm:";
        for (std::size_t i = 0; i < f["pairs"].size(); ++i)
          std::cout << " " << f["pairs"][i].get<int>() << ":" << f["residuals_mm"][i].get<double>();
        std::cout << "\n";
      }
    }
    if (j.contains("calibration_file")) std::cout << "wrote " << o.out_path << "\n";
  }
  if (refuse) {
    std::ostringstream os;
    os << "pair";
    for (const auto& f : result.outliers) os << " " << f.id;
    os << " does not fit the others (leave-one-out residual "
       << std::fixed << std::setprecision(1) << result.outliers.front().loo_residual_m * 1e3
       << " mm): check it, or rerun with --drop-outliers (or --keep-outliers)";
    if (!o.out_path.empty()) os << "; " << o.out_path << " not written";
    throw CliError(os.str());
  }
  return 0;
}

}  // namespace

Command addCalibrateCommand(CLI::App& app) {
  auto o = std::make_shared<CalibrateOptions>();
  app.add_option("--pairs", o->pairs_path,
                 "CSV of point pairs: k,p_x_mm,p_y_mm,p_z_mm,q_x_mm,q_y_mm,q_z_mm (p: manipulator, q: 3D camera)")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--out", o->out_path, "write the calibration file (YAML) here");
  app.add_flag("--json", o->json, "print one JSON object instead of text");
  auto* drop = app.add_flag("--drop-outliers", o->drop_outliers,
                            "refit without the pairs that do not fit, and report both fits");
  app.add_flag("--keep-outliers", o->keep_outliers,
               "accept the fit on all pairs even when some do not fit")
      ->excludes(drop);
  app.add_option("--outlier-min-mm", o->outlier_min_mm,
                 "a pair is never an outlier below this leave-one-out residual")
      ->capture_default_str()
      ->check(numberFrom0(false));
  app.add_option("--outlier-factor", o->outlier_factor,
                 "... nor below this times the RMS of the fit without it")
      ->capture_default_str()
      ->check(numberFrom0(false));
  app.add_option("--mt-pairs", o->mt_pairs_path,
                 "CSV of the static 2D calibration: k,face,x2d_mm,p_x_mm,p_y_mm,p_z_mm (a mark's x_2d on face A or "
                 "B, and the manipulator's contact point that made it); for mode none and the fallback")
      ->check(CLI::ExistingFile);
  app.add_option("--static-scale-tolerance", o->static_scale_tolerance,
                 "refuse a static fit whose mm in M per mm of x_2d differs from 1 by more than this")
      ->capture_default_str()
      ->check(numberFrom0(false));
  return [o] { return run(*o); };
}

}  // namespace billetmark::app
