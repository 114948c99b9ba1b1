// The twin's sensors at full resolution: one 2D MT frame (1936 x 1216, render + read-back +
// sensor model) and one 3D frame (1920 x 1200: projector depth pass, camera pass, read-back of
// depth, flags and intensity, error model, Z16). Targets (DESIGN.md budget): 2D <= 15 ms,
// 3D <= 40 ms. Wall time (llvmpipe renders on its own threads). Each iteration moves the billet on
// by 100 mm (a new frame's worth of surface) and uses a new frame seed. cpu_ms_all_threads is the
// process CPU time per frame over every thread: on a 2-core machine that others share, wall time
// swings with their load, this does much less.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <ctime>

#include "render/renderer.hpp"
#include "render_test_support.hpp"

namespace {

using namespace billetmark;

/// CPU time of the whole process (the calling thread, llvmpipe's and the sensor model's threads),
/// ms: the work a frame costs, whatever else runs on the machine.
double processCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return ts.tv_sec * 1e3 + ts.tv_nsec * 1e-6;
}

render::Renderer& renderer() {
  static render::Renderer r;
  return r;
}

void BM_MtFrame(benchmark::State& state, render::PixelFormat format) {
  render::SceneState scene = render::testing::lineScene();
  render::MtCameraConfig cam = render::defaultMtCamera(sim::BilletFace::kA, render::testing::sampleLine());
  cam.format = format;
  cam.bit_depth = format == render::PixelFormat::kMono8 ? 8 : 12;
  render::MtImage img;
  renderer().render(scene, cam, 0, img);  // compile the shaders once
  if (!img.error.empty()) {
    state.SkipWithError(img.error.c_str());
    return;
  }
  std::uint64_t seed = 1;
  const double head0 = scene.billets[0].T_world_billet.translation().y();
  const double cpu0 = processCpuMs();
  for (auto _ : state) {
    scene.billets[0].T_world_billet.translation().y() = head0 + 0.1 * static_cast<double>(seed % 40);
    renderer().render(scene, cam, seed++, img);
    benchmark::DoNotOptimize(img.mono8.data());
    benchmark::DoNotOptimize(img.mono16.data());
  }
  state.counters["cpu_ms_all_threads"] = (processCpuMs() - cpu0) / static_cast<double>(state.iterations());
  state.counters["Mpix"] = img.width * img.height * 1e-6;
}

void BM_DepthFrame(benchmark::State& state, bool truth) {
  render::SceneState scene = render::testing::lineScene();
  render::DepthCameraConfig cam = render::defaultDepthCamera(render::testing::sampleLine());
  cam.keep_truth = truth;
  render::DepthCapture cap;
  renderer().render(scene, cam, 0, cap);
  if (!cap.error.empty()) {
    state.SkipWithError(cap.error.c_str());
    return;
  }
  std::uint64_t seed = 1;
  const double head0 = scene.billets[0].T_world_billet.translation().y();
  const double cpu0 = processCpuMs();
  for (auto _ : state) {
    scene.billets[0].T_world_billet.translation().y() = head0 + 0.1 * static_cast<double>(seed % 3);
    renderer().render(scene, cam, seed++, cap);
    benchmark::DoNotOptimize(cap.depth_z16.data());
  }
  state.counters["cpu_ms_all_threads"] = (processCpuMs() - cpu0) / static_cast<double>(state.iterations());
  state.counters["Mpix"] = cap.intrinsics.width * cap.intrinsics.height * 1e-6;
}

BENCHMARK_CAPTURE(BM_MtFrame, mono8, render::PixelFormat::kMono8)
    ->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(10)->ReportAggregatesOnly(true);
BENCHMARK_CAPTURE(BM_MtFrame, mono16_12bit, render::PixelFormat::kMono16)
    ->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK_CAPTURE(BM_DepthFrame, z16_intensity, false)
    ->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(10)->ReportAggregatesOnly(true);
BENCHMARK_CAPTURE(BM_DepthFrame, with_truth_images, true)
    ->Unit(benchmark::kMillisecond)->UseRealTime()->Repetitions(5)->ReportAggregatesOnly(true);

}  // namespace

int main(int argc, char** argv) {
  std::printf("renderer: %s\n", renderer().glDescription().c_str());
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
