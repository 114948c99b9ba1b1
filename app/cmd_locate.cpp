// billetmark locate: relocalize a flaw start in one 3D camera frame (Fig. 6, Eqs. 4-5) and map
// it into the manipulator frame (Eq. 7) when a calibration is given.
#include <chrono>
#include <iomanip>
#include <iostream>
#include <memory>

#include "cli_error.hpp"
#include "cloud_io.hpp"
#include "commands.hpp"
#include "json_out.hpp"
#include "pipeline/face_extraction.hpp"
#include "pipeline/projection.hpp"
#include "scenarios/calibration_file.hpp"
#include "scenarios/pipeline_config.hpp"

namespace billetmark::app {

namespace {

constexpr double kRadToDeg = 180.0 / 3.14159265358979323846;

struct LocateOptions {
  std::string cloud_path;
  std::string intrinsics_path;
  std::string face = "A";
  double x2d_mm = 0.0;
  std::string calib_path;
  std::string method;  // empty: from the config file, else fast
  std::string config_path;
  bool json = false;
};

Json faceJson(const pipeline::FaceFit& f) {
  Json j;
  j["found"] = f.found;
  j["plane"] = {{"normal", vec(f.plane.normal, 1.0, 1e-9)},
                {"offset_mm", rounded(f.plane.offset_m * 1e3)}};
  j["region_points"] = f.region_points;
  j["inliers"] = f.inliers;
  j["rms_mm"] = rounded(f.rms_m * 1e3);
  j["x_min_mm"] = rounded(f.x_min_m * 1e3);
  j["x_max_mm"] = rounded(f.x_max_m * 1e3);
  j["width_x_mm"] = rounded(f.width_x_m * 1e3);
  j["width_mm"] = rounded(f.width_m * 1e3);
  j["edge_rows"] = f.edge_rows;
  return j;
}

int run(const LocateOptions& o) {
  scenarios::RelocalizationConfig cfg;
  if (!o.config_path.empty()) cfg = scenarios::loadRelocalizationConfig(o.config_path);
  if (o.method == "paper") cfg.method = pipeline::FaceExtractionMethod::kPaper;
  if (o.method == "fast") cfg.method = pipeline::FaceExtractionMethod::kFast;
  const pipeline::Face face = o.face == "A" ? pipeline::Face::kA : pipeline::Face::kB;

  std::optional<scenarios::CalibrationFile> calib;
  if (!o.calib_path.empty()) calib = scenarios::loadCalibrationFile(o.calib_path);

  const auto t0 = std::chrono::steady_clock::now();
  CloudReadOptions read;
  read.intrinsics_path = o.intrinsics_path;
  pipeline::PointCloud cloud;
  try {
    cloud = readCloud(o.cloud_path, read);
  } catch (const CloudReadError& e) {
    // A frame that cannot be read is a typed failure too: --json still prints the object.
    if (o.json) {
      Json j;
      j["cloud"] = o.cloud_path;
      j["method"] = pipeline::toString(cfg.method);
      j["face"] = o.face;
      j["x2d_mm"] = o.x2d_mm;
      j["status"] = e.status();
      j["error"] = e.what();
      std::cout << j.dump(2) << "\n";
    }
    throw;
  }
  const double load_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();

  const auto extractor = pipeline::makeFaceExtractor(cfg.method, cfg.face_extraction);
  const pipeline::FaceExtractionResult faces = extractor->extract(cloud);
  const auto t1 = std::chrono::steady_clock::now();
  pipeline::ProjectionResult proj;
  if (faces.ok()) proj = pipeline::projectFlawStart(faces.face(face), face, o.x2d_mm * 1e-3, cfg.projection);
  const double proj_ms =
      std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();

  Json j;
  j["cloud"] = o.cloud_path;
  j["method"] = pipeline::toString(cfg.method);
  j["face"] = o.face;
  j["x2d_mm"] = o.x2d_mm;
  j["reference_edge"] = pipeline::toString(cfg.projection.edge(face));
  j["status"] = faces.ok() ? (proj.ok ? "ok" : "projection_failed") : pipeline::toString(faces.status);
  if (!faces.ok()) j["error"] = faces.message;
  else if (!proj.ok) j["error"] = proj.message;
  j["points"] = {{"width", cloud.width}, {"height", cloud.height}, {"valid", faces.input_points},
                 {"cropped", faces.cropped_points}};
  if (proj.ok) {
    j["point_cam_mm"] = vec(proj.point_cam_m, 1e3);
    if (calib) {
      j["point_manip_mm"] = vec(calib->T_manip_cam3d.apply(proj.point_cam_m), 1e3);
      j["calibration_file"] = o.calib_path;
    }
  }
  j["faces"] = {{"A", faceJson(faces.a)}, {"B", faceJson(faces.b)}};
  if (faces.ok()) {
    const auto& p = faces.pose;
    j["ridge"] = {{"point_mm", vec(p.ridge_at_y0, 1e3)}, {"direction", vec(p.ridge_direction, 1.0, 1e-9)}};
    j["pose"] = {{"roll_deg", rounded(p.roll_rad * kRadToDeg)},
                 {"yaw_deg", rounded(p.yaw_rad * kRadToDeg)},
                 {"lateral_mm", rounded(p.lateral_m * 1e3)},
                 {"height_mm", rounded(p.height_m * 1e3)}};
  }
  Json timings;
  timings["load"] = rounded(load_ms, 1e-3);
  for (const auto& s : faces.timings) timings[s.step] = rounded(s.ms, 1e-3);
  timings["projection"] = rounded(proj_ms, 1e-3);
  timings["extraction_total"] = rounded(faces.totalMs(), 1e-3);
  j["timings_ms"] = timings;

  if (o.json) {
    std::cout << j.dump(2) << "\n";
  } else if (faces.ok() && proj.ok) {
    std::cout << std::fixed << std::setprecision(3);
    auto pr = [](const Eigen::Vector3d& v) {
      std::ostringstream os;
      os << std::fixed << std::setprecision(3) << "[" << v.x() * 1e3 << ", " << v.y() * 1e3
         << ", " << v.z() * 1e3 << "]";
      return os.str();
    };
    std::cout << "flaw start, face " << o.face << " at x_2d = " << o.x2d_mm << " mm ("
              << pipeline::toString(cfg.method) << " method)\n";
    std::cout << "  3D camera frame:   " << pr(proj.point_cam_m) << " mm\n";
    if (calib)
      std::cout << "  manipulator frame: " << pr(calib->T_manip_cam3d.apply(proj.point_cam_m))
                << " mm\n";
    for (pipeline::Face f : {pipeline::Face::kA, pipeline::Face::kB}) {
      const auto& ff = faces.face(f);
      std::cout << "  face " << pipeline::toString(f) << ": x " << ff.x_min_m * 1e3 << " .. "
                << ff.x_max_m * 1e3 << " mm (L' " << ff.width_x_m * 1e3 << " mm, width "
                << ff.width_m * 1e3 << " mm), " << ff.inliers << " inliers, RMS "
                << ff.rms_m * 1e3 << " mm\n";
    }
    std::cout << "  billet pose: roll " << faces.pose.roll_rad * kRadToDeg << " deg, yaw "
              << faces.pose.yaw_rad * kRadToDeg << " deg, lateral " << faces.pose.lateral_m * 1e3
              << " mm, height " << faces.pose.height_m * 1e3 << " mm\n";
    std::cout << "  time: load " << load_ms << " ms, extraction " << faces.totalMs() << " ms (";
    for (std::size_t i = 0; i < faces.timings.size(); ++i)
      std::cout << (i ? ", " : "") << faces.timings[i].step << " " << faces.timings[i].ms;
    std::cout << ")\n";
  }
  if (!faces.ok())
    throw CliError(o.cloud_path + ": " + pipeline::toString(faces.status) + ": " + faces.message);
  if (!proj.ok) throw CliError(o.cloud_path + ": " + proj.message);
  return 0;
}

}  // namespace

Command addLocateCommand(CLI::App& app) {
  auto o = std::make_shared<LocateOptions>();
  app.add_option("--cloud", o->cloud_path,
                 "3D camera frame: .pcd (organized or not) or .ply in mm, or a 16-bit depth .png")
      ->required();
  app.add_option("--intrinsics", o->intrinsics_path,
                 "intrinsics YAML of a depth PNG (default: the PNG's path with .yaml)");
  app.add_option("--face", o->face, "the face the 2D camera saw the flaw on")
      ->required()
      ->check(CLI::IsMember({"A", "B"}));
  app.add_option("--x2d", o->x2d_mm, "the flaw start across the face, from the 2D camera (mm)")
      ->required();
  app.add_option("--calib", o->calib_path, "calibration file from `billetmark calibrate`")
      ->check(CLI::ExistingFile);
  app.add_option("--method", o->method, "face extraction: fast (default) or paper (PCL, Fig. 6)")
      ->check(CLI::IsMember({"fast", "paper"}));
  app.add_option("--config", o->config_path,
                 "relocalization parameters (YAML: method, face_extraction, projection)")
      ->check(CLI::ExistingFile);
  app.add_flag("--json", o->json, "print one JSON object instead of text");
  return [o] { return run(*o); };
}

}  // namespace billetmark::app
