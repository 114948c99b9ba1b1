// Writes the raw bytes of a fixed set of frames (MT faces A and B in Mono8 and Mono16 at several
// billet positions and seeds, 3D frames with truth images) to one file per frame in a folder, for
// byte-for-byte comparisons of the renderer before and after a change: render_dump DIR.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "render/renderer.hpp"
#include "render_test_support.hpp"

using namespace billetmark;

namespace {
template <class T>
void put(std::ofstream& out, const std::vector<T>& v) {
  out.write(reinterpret_cast<const char*>(v.data()), static_cast<std::streamsize>(v.size() * sizeof(T)));
}
}  // namespace

int main(int argc, char** argv) {
  const std::string dir = argc > 1 ? argv[1] : "/tmp/render_dump";
  std::filesystem::create_directories(dir);
  render::Renderer r;
  if (!r.status().empty()) {
    std::fprintf(stderr, "%s\n", r.status().c_str());
    return 1;
  }
  int frames = 0;
  auto writeDepth = [&](const render::DepthCapture& cap) {
    std::ofstream out(dir + "/d3_" + std::to_string(frames++) + ".raw", std::ios::binary);
    out << cap.error;
    put(out, cap.depth_z16);
    put(out, cap.intensity);
    put(out, cap.ideal_depth_m);
    put(out, cap.surface);
    put(out, cap.effects);
  };
  for (const double head : {10.3, 10.45, 10.9, 9.0, 12.0}) {
    render::SceneState scene = render::testing::lineScene(head);
    for (const sim::BilletFace face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
      for (const bool m16 : {false, true}) {
        render::MtCameraConfig cam = render::defaultMtCamera(face, render::testing::sampleLine());
        cam.format = m16 ? render::PixelFormat::kMono16 : render::PixelFormat::kMono8;
        cam.bit_depth = m16 ? 12 : 8;
        const std::uint64_t seed = static_cast<std::uint64_t>(head * 100) + (m16 ? 7 : 3);
        const render::MtImage img = r.render(scene, cam, seed);
        std::ofstream out(dir + "/mt_" + std::to_string(frames++) + ".raw", std::ios::binary);
        out << img.error;
        put(out, img.mono8);
        put(out, img.mono16);
      }
    }
    for (const bool truth : {false, true}) {
      render::DepthCameraConfig d = render::defaultDepthCamera(render::testing::sampleLine());
      d.keep_truth = truth;
      const render::DepthCapture cap = r.render(scene, d, static_cast<std::uint64_t>(head * 10) + truth);
      writeDepth(cap);
    }
  }
  // Billet ends in view (the band then ends inside the image), more ground patches, other
  // texture seeds and lens, the error model with other settings and thread counts.
  const render::LineLayout line = render::testing::sampleLine();
  int variant = 0;
  for (const double head : {line.mt_station_y_m + 0.02, line.mt_station_y_m + 0.08, line.mt_station_y_m + 13.95,
                            line.depth_station_y_m + 0.05, line.depth_station_y_m + 13.9}) {
    render::SceneState scene = render::testing::lineScene(head);
    scene.appearance.grinding_coverage = variant % 2 == 0 ? 0.5 : 0.15;
    scene.billets[0].geometry.texture_seed = 100 + static_cast<std::uint64_t>(variant);
    for (const sim::BilletFace face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
      render::MtCameraConfig cam = render::defaultMtCamera(face, line);
      if (variant == 2) cam.k1 = 0.0;
      const render::MtImage img = r.render(scene, cam, 900 + static_cast<std::uint64_t>(variant));
      std::ofstream out(dir + "/mt_" + std::to_string(frames++) + ".raw", std::ios::binary);
      out << img.error;
      put(out, img.mono8);
    }
    render::DepthCameraConfig d = render::defaultDepthCamera(line);
    d.keep_truth = true;
    d.worker_threads = 1 + variant % 3;
    if (variant == 1) d.noise_enabled = false;
    if (variant == 2) d.quantization_enabled = false;
    if (variant == 3) d.flying_pixels_enabled = false, d.dropout_fraction = 0.2, d.outlier_fraction = 0.05;
    const render::DepthCapture cap = r.render(scene, d, 700 + static_cast<std::uint64_t>(variant));
    writeDepth(cap);
    ++variant;
  }
  std::printf("%d frames in %s\n", frames, dir.c_str());
  return 0;
}
