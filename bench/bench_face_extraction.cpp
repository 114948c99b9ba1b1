// Face extraction + projection on one 1920 x 1200 organized frame: the fast path and the paper's
// PCL path on the same cloud in the same run, and a one-pass read of the cloud as the floor.
// Also the pose refresh's fit (faces over +-150 mm along y_3d and the sections' turn) on the full
// frame and on every second pixel of every second row, as the controller does it.
// Prints the medians, the ratios and the process's peak RSS.
#include <benchmark/benchmark.h>
#include <sys/resource.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <string>
#include <thread>

#include "bench_support.hpp"
#include "face_test_support.hpp"
#include "pipeline/face_extraction.hpp"
#include "pipeline/projection.hpp"

namespace {

using namespace billetmark;

const pipeline::PointCloud& benchCloud() {
  static const pipeline::PointCloud cloud = [] {
    sim::AnalyticSceneConfig scene;  // 1920 x 1200, 0.1 mm noise, 1% outliers, 5% dropouts
    const double deg = 3.14159265358979323846 / 180.0;
    const sim::AnalyticCloud f = sim::renderAnalyticCloud(scene, {5 * deg, 1 * deg, 0.01, -0.005}, 1);
    return testing::toCloud(f.frame);
  }();
  return cloud;
}

void BM_OnePassRead(benchmark::State& state) {
  const pipeline::PointCloud& cloud = benchCloud();
  for (auto _ : state) {
    double sum = 0.0;
    for (const auto& p : cloud.points)
      if (pipeline::isValidPoint(p)) sum += p.z();
    benchmark::DoNotOptimize(sum);
  }
}

void extractAndProject(benchmark::State& state, pipeline::FaceExtractionMethod method) {
  const pipeline::PointCloud& cloud = benchCloud();
  const auto extractor = pipeline::makeFaceExtractor(method);
  for (auto _ : state) {
    const pipeline::FaceExtractionResult r = extractor->extract(cloud);
    if (!r.ok()) {
      state.SkipWithError(r.message.c_str());
      return;
    }
    const auto p = pipeline::projectFlawStart(r.a, pipeline::Face::kA, 0.055);
    benchmark::DoNotOptimize(p.point_cam_m);
  }
}

void BM_Fast(benchmark::State& state) { extractAndProject(state, pipeline::FaceExtractionMethod::kFast); }

/// The refresh's fit with the controller's defaults (crop +-150 mm, twist inliers within 1 mm,
/// 2000 points per half-face on a full frame), on the cloud decimated by `step` (in the timing).
void refreshFit(benchmark::State& state, int step) {
  const pipeline::PointCloud& full = benchCloud();
  pipeline::FaceExtractionConfig fc = pipeline::FaceExtractionConfig{}.decimatedBy(step);
  fc.crop_y_half_m = 0.15;
  const auto extractor = pipeline::makeFaceExtractor(pipeline::FaceExtractionMethod::kFast, fc);
  for (auto _ : state) {
    const pipeline::PointCloud small = step > 1 ? pipeline::decimated(full, step) : pipeline::PointCloud{};
    const pipeline::PointCloud& cloud = step > 1 ? small : full;
    const pipeline::FaceExtractionResult r = extractor->extract(cloud);
    if (!r.ok()) {
      state.SkipWithError(r.message.c_str());
      return;
    }
    const pipeline::SectionTurnRate t =
        pipeline::measureSectionTurnRate(cloud, r, 0.15, 0.001, std::max(3, 2000 / (step * step)));
    benchmark::DoNotOptimize(t.rad_per_m);
  }
}
void BM_RefreshFitFullFrame(benchmark::State& state) { refreshFit(state, 1); }
void BM_RefreshFitEverySecondPixel(benchmark::State& state) { refreshFit(state, 2); }
void BM_Paper(benchmark::State& state) { extractAndProject(state, pipeline::FaceExtractionMethod::kPaper); }

BENCHMARK(BM_OnePassRead)->Unit(benchmark::kMillisecond)->Repetitions(15)->ReportAggregatesOnly(true);
BENCHMARK(BM_Fast)->Unit(benchmark::kMillisecond)->Repetitions(15)->ReportAggregatesOnly(true);
BENCHMARK(BM_Paper)->Unit(benchmark::kMillisecond)->Iterations(1)->Repetitions(5)->ReportAggregatesOnly(true);
BENCHMARK(BM_RefreshFitFullFrame)->Unit(benchmark::kMillisecond)->Repetitions(7)->ReportAggregatesOnly(true);
BENCHMARK(BM_RefreshFitEverySecondPixel)->Unit(benchmark::kMillisecond)->Repetitions(7)->ReportAggregatesOnly(true);

/// Console output as usual, plus the medians kept for the ratios.
}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  benchCloud();  // render once, outside the timings
  bench::MedianReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  const double floor = reporter.median_ms["BM_OnePassRead"];
  const double fast = reporter.median_ms["BM_Fast"], paper = reporter.median_ms["BM_Paper"];
  std::printf("\nmachine: %s, %u hardware threads\n", bench::cpuModel().c_str(),
              std::thread::hardware_concurrency());
  std::printf("cloud: 1920 x 1200 organized, %zu valid points\n", pipeline::countValid(benchCloud()));
  std::printf("median_ms one_pass_read=%.3f fast=%.3f paper=%.3f\n", floor, fast, paper);
  if (fast > 0.0) std::printf("ratio paper/fast=%.1f\n", paper / fast);
  if (floor > 0.0) std::printf("ratio fast/one_pass_read=%.2f\n", fast / floor);
  const double rf = reporter.median_ms["BM_RefreshFitFullFrame"], rh = reporter.median_ms["BM_RefreshFitEverySecondPixel"];
  std::printf("median_ms refresh_fit full_frame=%.3f every_second_pixel=%.3f\n", rf, rh);
  if (rh > 0.0) std::printf("ratio refresh_fit full_frame/every_second_pixel=%.1f\n", rf / rh);
  std::printf("peak_rss_mb=%.1f (whole process: frame render, both paths)\n", bench::peakRssMb());
  return 0;
}
