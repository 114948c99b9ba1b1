// Writes sample sensor images of the default line to a folder (default /tmp/render_samples):
// MT frames of cameras A and B, the 3D camera's depth (Z16 and a preview) and intensity, a VTK
// scene. For looking at, not a test.
#include <chrono>
#include <cstdlib>
#include <ctime>
#include <cstdio>
#include <filesystem>
#include <string>
#include <algorithm>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "render/image_io.hpp"
#include "render/renderer.hpp"
#include "render/vtk_export.hpp"
#include "render_test_support.hpp"

using namespace billetmark;

static double cpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

int main(int argc, char** argv) {
  const std::string dir = argc > 1 ? argv[1] : "/tmp/render_samples";
  std::filesystem::create_directories(dir);
  render::Renderer r;
  if (!r.status().empty()) {
    std::fprintf(stderr, "%s\n", r.status().c_str());
    return 1;
  }
  std::printf("%s\n", r.glDescription().c_str());
  const render::SceneState scene = render::testing::lineScene();
  const bool write_files = argc <= 2;  // a frame count: timing only
  auto check = [&](const std::string& e) {
    if (!e.empty() && write_files) std::fprintf(stderr, "error: %s\n", e.c_str());
  };
  for (const sim::BilletFace face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
    const render::MtCameraConfig cam = render::defaultMtCamera(face);
    const auto t0 = std::chrono::steady_clock::now();
    const render::MtImage img = r.render(scene, cam, 1);
    const auto t1 = std::chrono::steady_clock::now();
    check(img.error);
    std::printf("MT %s: %.1f ms, %zu flaws, %zu indications\n", cam.name.c_str(),
                std::chrono::duration<double, std::milli>(t1 - t0).count(), img.flaws.size(),
                img.indications.size());
    if (write_files) {
      check(render::writeMtPng(dir + "/mt_" + cam.name + ".png", img));
      // For looking closely: a full-resolution crop around the first flaw, and the whole frame
      // with the dark end stretched (x4) to show the background texture.
      const cv::Mat m(img.height, img.width, CV_8UC1, const_cast<std::uint8_t*>(img.mono8.data()));
      if (!img.flaws.empty() && !img.flaws.front().centre_px.empty()) {
        const Eigen::Vector2d c = img.flaws.front().centre_px[img.flaws.front().centre_px.size() / 2];
        const int x0 = std::clamp(static_cast<int>(c.x()) - 350, 0, img.width - 700);
        const int y0 = std::clamp(static_cast<int>(c.y()) - 250, 0, img.height - 500);
        cv::imwrite(dir + "/mt_" + cam.name + "_crop.png", m(cv::Rect(x0, y0, 700, 500)));
      }
      cv::Mat stretched;
      m.convertTo(stretched, CV_8UC1, 4.0);
      cv::imwrite(dir + "/mt_" + cam.name + "_x4.png", stretched);
    }
  }
  render::DepthCameraConfig d = render::defaultDepthCamera();
  d.keep_truth = true;
  const auto t0 = std::chrono::steady_clock::now();
  const render::DepthCapture cap = r.render(scene, d, 1);
  const auto t1 = std::chrono::steady_clock::now();
  check(cap.error);
  std::printf("3D: %.1f ms, %zu flaws\n", std::chrono::duration<double, std::milli>(t1 - t0).count(),
              cap.flaws.size());
  if (write_files) check(render::writeZ16Png(dir + "/depth_z16.png", cap));
  if (write_files) check(render::writeDepthPreviewPng(dir + "/depth_preview.png", cap, 0.5, 1.6));
  if (write_files) check(render::writeIntensityPng(dir + "/intensity.png", cap));
  if (write_files) check(render::writeVtkScene(dir + "/scene.vtm", scene, {&cap},
                              {{"C3", d.T_world_camera, d.intrinsics, 0.3}}));
  // Steady-state timing (the first frames above include shader compilation).
  if (argc > 2) {
    const int n = std::stoi(argv[2]);
    render::MtImage img;
    render::DepthCapture c3;
    d.keep_truth = false;
    render::MtCameraConfig ca = render::defaultMtCamera(sim::BilletFace::kA);
    if (const char* step = std::getenv("MT_STEP")) ca.mesh_step_m = std::atof(step);
    if (const char* step = std::getenv("D3_STEP")) d.mesh_step_m = std::atof(step);
    double best_mt = 1e9, best_3d = 1e9, cpu_mt = 1e9, cpu_3d = 1e9;
    for (int i = 0; i < n; ++i) {
      const auto a = std::chrono::steady_clock::now();
      const double ca0 = cpuMs();
      r.render(scene, ca, 100 + i, img);
      const auto b = std::chrono::steady_clock::now();
      const double ca1 = cpuMs();
      r.render(scene, d, 100 + i, c3);
      const auto c = std::chrono::steady_clock::now();
      cpu_mt = std::min(cpu_mt, ca1 - ca0);
      cpu_3d = std::min(cpu_3d, cpuMs() - ca1);
      best_mt = std::min(best_mt, std::chrono::duration<double, std::milli>(b - a).count());
      best_3d = std::min(best_3d, std::chrono::duration<double, std::milli>(c - b).count());
    }
    std::printf("best of %d: MT %.2f ms (cpu %.2f), 3D %.2f ms (cpu %.2f)\n", n, best_mt, cpu_mt, best_3d, cpu_3d);
  }
  return 0;
}
