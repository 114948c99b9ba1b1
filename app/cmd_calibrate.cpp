// billetmark calibrate: the ICP solve of Section 5.2 / 6.1 (Algorithm 3) on point pairs.
#include <chrono>
#include <ctime>
#include <iomanip>
#include <iostream>
#include <memory>
#include <sstream>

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
};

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

  // Residual of every input pair, in input order, against the transform that is kept.
  std::vector<double> residuals;
  std::vector<int> all_ids;
  for (const auto& p : pairs) {
    residuals.push_back((p.p_manip_m - T.apply(p.q_cam_m)).norm());
    all_ids.push_back(p.id);
  }

  Json j;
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
      ->check(CLI::PositiveNumber);
  app.add_option("--outlier-factor", o->outlier_factor,
                 "... nor below this times the RMS of the fit without it")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  return [o] { return run(*o); };
}

}  // namespace billetmark::app
