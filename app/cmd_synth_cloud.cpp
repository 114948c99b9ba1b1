// billetmark synth-cloud: a 3D camera frame of the billet from the analytic twin, with the exact
// geometry beside it, for trying `locate` without a camera.
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>

#include "cli_error.hpp"
#include "cloud_io.hpp"
#include "commands.hpp"
#include "json_out.hpp"
#include "pipeline/point_cloud.hpp"
#include "sim/analytic_cloud.hpp"

namespace billetmark::app {

namespace {

constexpr double kDegToRad = 3.14159265358979323846 / 180.0;

struct SynthOptions {
  std::string out_path;
  std::string truth_path;
  double roll_deg = 0.0, yaw_deg = 0.0, lateral_mm = 0.0, height_mm = 0.0;
  std::uint64_t seed = 1;
  int width = 1920, height = 1200;
  double noise_mm = 0.1, outlier_fraction = 0.01, dropout_fraction = 0.05;
  bool no_effects = false;
  bool unorganized = false;
};

Json truthJson(const sim::FaceTruth& f) {
  return {{"normal", vec(f.normal, 1.0, 1e-12)},
          {"offset_mm", rounded(f.offset_m * 1e3, 1e-9)},
          {"x_min_mm", rounded(f.xmin_at_y0.x() * 1e3, 1e-9)},
          {"x_max_mm", rounded(f.xmax_at_y0.x() * 1e3, 1e-9)},
          {"edge_min_mm", vec(f.xmin_at_y0, 1e3, 1e-9)},
          {"edge_max_mm", vec(f.xmax_at_y0, 1e3, 1e-9)}};
}

int run(const SynthOptions& o) {
  sim::AnalyticSceneConfig scene;
  // Same focal length as the full camera: smaller frames keep the pixel pitch, see less.
  scene.camera = sim::croppedIntrinsics(scene.camera, o.width, o.height);
  scene.noise_sigma_m = o.noise_mm * 1e-3;
  scene.outlier_fraction = o.outlier_fraction;
  scene.dropout_fraction = o.dropout_fraction;
  if (o.no_effects) scene = sim::withoutSensorEffects(scene);
  if (const std::string why = scene.validate(); !why.empty()) throw CliError("synth-cloud: " + why);
  sim::BilletPoseOffset pose{o.roll_deg * kDegToRad, o.yaw_deg * kDegToRad, o.lateral_mm * 1e-3,
                             o.height_mm * 1e-3};
  if (const std::string why = sim::validatePose(pose); !why.empty())
    throw CliError("synth-cloud: " + why);
  const sim::AnalyticCloud frame = sim::renderAnalyticCloud(scene, pose, o.seed);
  if (!frame.error.empty()) throw CliError("synth-cloud: " + frame.error);

  const auto& k = frame.frame.intrinsics;
  pipeline::PointCloud cloud = pipeline::cloudFromDepth(
      frame.frame.depth_m, k.width, k.height, {k.fx_px, k.fy_px, k.cx_px, k.cy_px});
  if (o.unorganized) {
    pipeline::PointCloud flat;
    for (const auto& p : cloud.points)
      if (pipeline::isValidPoint(p)) flat.points.push_back(p);
    flat.width = static_cast<int>(flat.points.size());
    flat.height = 1;
    cloud = std::move(flat);
  }
  const std::string ext = std::filesystem::path(o.out_path).extension().string();
  if (ext == ".png") {
    if (o.unorganized) throw CliError("synth-cloud: a depth PNG is always organized");
    writeDepthPng(o.out_path, cloud);
  } else {
    writeCloud(o.out_path, cloud);
  }
  Json truth;
  truth["cloud"] = o.out_path;
  truth["seed"] = o.seed;
  truth["pose"] = {{"roll_deg", o.roll_deg}, {"yaw_deg", o.yaw_deg}, {"lateral_mm", o.lateral_mm},
                   {"height_mm", o.height_mm}};
  truth["faces"] = {{"A", truthJson(frame.face_a)}, {"B", truthJson(frame.face_b)}};
  truth["ridge_mm"] = vec(frame.ridge_at_y0, 1e3, 1e-9);
  truth["centre_mm"] = vec(frame.centre_at_y0, 1e3, 1e-9);
  if (!o.truth_path.empty()) {
    std::ofstream f(o.truth_path);
    if (!f) throw CliError(o.truth_path + ": cannot write");
    f << truth.dump(2) << "\n";
  }
  std::cout << "wrote " << o.out_path << " (" << k.width << " x " << k.height << ", "
            << pipeline::countValid(cloud) << " valid points)";
  if (!o.truth_path.empty()) std::cout << " and its ground truth " << o.truth_path;
  std::cout << "\n";
  return 0;
}

}  // namespace

Command addSynthCloudCommand(CLI::App& app) {
  auto o = std::make_shared<SynthOptions>();
  app.add_option("--out", o->out_path, "output: .pcd (binary, mm), .ply (mm) or .png (Z16 + .yaml)")
      ->required();
  app.add_option("--truth", o->truth_path, "write the exact geometry (JSON) here");
  app.add_option("--roll-deg", o->roll_deg, "billet roll about the travel axis")->capture_default_str();
  app.add_option("--yaw-deg", o->yaw_deg, "billet yaw about the vertical")->capture_default_str();
  app.add_option("--lateral-mm", o->lateral_mm, "billet offset across the line (world +X)")->capture_default_str();
  app.add_option("--height-mm", o->height_mm, "billet offset upward (world +Z)")->capture_default_str();
  app.add_option("--seed", o->seed, "noise seed (same seed, same frame)")->capture_default_str();
  app.add_option("--width", o->width, "frame width, px (same focal length)")->capture_default_str()->check(CLI::Range(16, 8192));
  app.add_option("--height", o->height, "frame height, px")->capture_default_str()->check(CLI::Range(16, 8192));
  app.add_option("--noise-mm", o->noise_mm, "depth noise sigma")->capture_default_str();
  app.add_option("--outlier-fraction", o->outlier_fraction, "speckle outliers, share of pixels")->capture_default_str();
  app.add_option("--dropout-fraction", o->dropout_fraction, "random dropouts, share of pixels")->capture_default_str();
  app.add_flag("--no-effects", o->no_effects, "exact depth: no noise, dropouts, outliers or flying pixels");
  app.add_flag("--unorganized", o->unorganized, "write the valid points only, without the grid");
  return [o] { return run(*o); };
}

}  // namespace billetmark::app
