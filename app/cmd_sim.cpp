// billetmark sim: the twin at one moment, written out for people to look at: both MT frames,
// the 3D camera's depth, intensity and cloud, and the scene as VTK for ParaView.
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <sstream>

#include "cli_error.hpp"
#include "cloud_io.hpp"
#include "commands.hpp"
#include "hal/sim_line.hpp"
#include "json_out.hpp"
#include "pipeline/point_cloud.hpp"
#include "render/image_io.hpp"
#include "render/renderer.hpp"
#include "render/vtk_export.hpp"
#include "scenarios/scenario.hpp"
#include "trial.hpp"

namespace billetmark::app {

namespace {

namespace fs = std::filesystem;

struct SimOptions {
  std::string scenario;
  std::vector<std::string> sets;
  double at_m = 12.0;
  std::string out_dir;
};

int runSim(const SimOptions& o) {
  const scenarios::Scenario sc = scenarios::loadScenario(o.scenario, o.sets);
  const TrialSpec spec = scenarioTrialSpec(sc);
  const std::string err = spec.validate();
  if (!err.empty()) throw CliError(sc.origin + ": " + err);
  if (!(o.at_m >= 0.0) || !std::isfinite(o.at_m)) throw CliError("--at-m must be >= 0");
  const fs::path dir(o.out_dir);
  std::error_code ec;

  hal::SimLine line(spec.line, sc.seed);
  sim::Twin& twin = line.twin();
  // The scenario's first billet with a flaw on each face near the 3D camera's plane when its head
  // has travelled at_m, so that every camera has something to show.
  sim::BilletGeometry g = spec.billet;
  const double head0 = spec.head_start_y_m;
  const double head_at = head0 + o.at_m;
  {
    // Past this the billet's middle is beyond the last roller and it tips off the table's end.
    const sim::LineConfig& lc = spec.line.twin.line;
    const double max_at = lc.last_roller_y_m + 0.5 * g.length_m - lc.roller_pitch_m - head0;
    if (o.at_m > max_at) {
      std::ostringstream m;
      m << "--at-m " << o.at_m << ": the roller table ends at y = " << lc.last_roller_y_m << " m, and a "
        << g.length_m << " m billet starting with its head at y = " << head0 << " m stays on it for at most "
        << std::fixed << std::setprecision(1) << max_at << " m of travel";
      throw CliError(m.str());
    }
  }
  fs::create_directories(dir, ec);
  if (ec) throw CliError("cannot create " + dir.string() + ": " + ec.message());
  const double y3d = spec.line.camera3d.T_world_camera.translation().y();
  const double y2d = hal::mtCameraGeometry(spec.line.camera_a, sim::BilletFace::kA, spec.line.layout).row0_y_m;
  std::vector<sim::FlawLine> flaws;
  for (auto [face, y] : {std::pair{sim::BilletFace::kA, y2d}, std::pair{sim::BilletFace::kB, y2d},
                         std::pair{sim::BilletFace::kA, y3d}, std::pair{sim::BilletFace::kB, y3d}}) {
    const double start = head_at - y - 0.05;  // 50 mm ahead of the camera's line at that moment
    if (start < 0.1 || start + 0.3 > g.length_m - 0.1) continue;
    sim::FlawLine f;
    f.id = static_cast<int>(flaws.size()) + 1;
    f.face = face;
    f.across_m = face == sim::BilletFace::kA ? 0.045 : 0.095;
    f.start_m = start;
    f.length_m = 0.3;
    f.width_m = 0.001;
    f.contrast = 0.5;
    flaws.push_back(f);
  }
  twin.addBillet(g, flaws, head0);
  const double speed = std::max(1e-3, spec.line.twin.line.roller_surface_speed_m_s);
  std::cerr << "sim: running the twin to " << o.at_m << " m of travel (" << o.at_m / speed << " s)\n";
  while (twin.billetTravel(0) < o.at_m && twin.timeS() < o.at_m / speed * 2 + 10 && twin.physicsFault().empty())
    twin.stepFor(0.05);
  if (!twin.physicsFault().empty()) throw CliError(twin.physicsFault());

  std::vector<std::string> written;
  auto check = [&](const std::string& e, const fs::path& p) {
    if (!e.empty()) throw CliError("cannot write " + p.string() + ": " + e);
    written.push_back(p.filename().string());
  };
  for (auto face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
    // No billet under a camera at this moment is not an error of the scenario.
    if (!render::validateView(line.scene(), face == sim::BilletFace::kA ? spec.line.camera_a : spec.line.camera_b)
             .empty()) {
      std::cerr << "sim: no billet under 2D camera " << sim::toString(face) << " at " << o.at_m
                << " m of travel: no frame written\n";
      continue;
    }
    const render::MtImage img = line.capture2d(face, sc.seed);
    if (!img.error.empty()) throw CliError(std::string("2D camera ") + sim::toString(face) + ": " + img.error);
    const fs::path p = dir / (std::string("mt_") + sim::toString(face) + ".png");
    check(render::writeMtPng(p.string(), img), p);
  }
  const bool have3d = render::validateView(line.scene(), spec.line.camera3d).empty();
  const render::DepthCapture c = have3d ? line.capture3d(sc.seed) : render::DepthCapture{};
  if (have3d && !c.error.empty()) throw CliError("3D camera: " + c.error);
  if (!have3d) {
    std::cerr << "sim: no billet under the 3D camera at " << o.at_m
              << " m of travel: no depth frame or cloud written (its camera is at y = "
              << spec.line.camera3d.T_world_camera.translation().y() << " m)\n";
  } else {
    check(render::writeZ16Png((dir / "depth_z16.png").string(), c), dir / "depth_z16.png");
    check(render::writeIntensityPng((dir / "intensity.png").string(), c), dir / "intensity.png");
    const pipeline::PointCloud cloud = pipeline::cloudFromZ16(
        c.depth_z16, c.intrinsics.width, c.intrinsics.height, c.depth_scale_m,
        {c.intrinsics.fx_px, c.intrinsics.fy_px, c.intrinsics.cx_px, c.intrinsics.cy_px});
    writeCloud((dir / "cloud.pcd").string(), cloud);
    written.push_back("cloud.pcd");
  }
  std::vector<render::VtkCameraMarker> cams;
  cams.push_back({"C3", spec.line.camera3d.T_world_camera, spec.line.camera3d.intrinsics, 0.3});
  cams.push_back({"CA", spec.line.camera_a.T_world_camera, spec.line.camera_a.intrinsics, 0.2});
  cams.push_back({"CB", spec.line.camera_b.T_world_camera, spec.line.camera_b.intrinsics, 0.2});
  render::VtkExportOptions vo;
  vo.cloud_stride = 2;
  check(render::writeVtkScene((dir / "scene.vtm").string(), line.scene(),
                              have3d ? std::vector<const render::DepthCapture*>{&c}
                                     : std::vector<const render::DepthCapture*>{},
                              cams, vo), dir / "scene.vtm");

  // Ground truth at that moment.
  Json truth;
  const Eigen::Isometry3d T = twin.billetPose(0);
  truth["time_s"] = rounded(twin.timeS(), 1e-4);
  truth["travel_m"] = rounded(twin.billetTravel(0), 1e-6);
  truth["T_world_billet"] = {{"R", mat(T.linear())}, {"t_mm", vec(T.translation(), 1e3, 1e-4)}};
  truth["flaws"] = Json::array();
  for (const auto& f : twin.flawLinesWorld(0)) {
    truth["flaws"].push_back({{"id", f.flaw_id}, {"start_world_mm", vec(f.start_world, 1e3, 1e-3)},
                              {"end_world_mm", vec(f.end_world, 1e3, 1e-3)}});
  }
  std::ofstream(dir / "truth.json") << truth.dump(2) << "\n";
  written.push_back("truth.json");
  std::cout << "the twin at " << o.at_m << " m of travel (t = " << twin.timeS() << " s): ";
  for (size_t i = 0; i < written.size(); ++i) std::cout << (i ? ", " : "") << written[i];
  std::cout << " in " << dir.string() << "\n";
  return 0;
}

}  // namespace

Command addSimCommand(CLI::App& app) {
  auto o = std::make_shared<SimOptions>();
  app.add_option("--scenario", o->scenario, "Scenario YAML file")->required()->check(CLI::ExistingFile);
  app.add_option("--set", o->sets, "Override a scenario key: key.path=value (repeatable)");
  app.add_option("--at-m", o->at_m, "Travel of the billet's head from its start, m")->capture_default_str();
  app.add_option("--out", o->out_dir, "Output directory")->required();
  return [o] { return runSim(*o); };
}

}  // namespace billetmark::app
