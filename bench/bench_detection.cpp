// 2D detection per 1936 x 1216 MT frame (flaws and every kind of clutter), beside a one-pass read
// of the frame as the floor; the SIFT-like descriptor match in its search window (Eqs. 2-3)
// beside OpenCV's SIFT computed at the same keypoint and searched the same way.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <thread>

#include "bench_support.hpp"
#include "mt_generator.hpp"
#include "pipeline/descriptor.hpp"
#include "pipeline/detection.hpp"
#include "pipeline/point_cloud.hpp"

namespace {
using namespace billetmark;
namespace bt = billetmark::testing;

constexpr int kFrames = 12;

const bt::MtStreamConfig& streamConfig() {
  static const bt::MtStreamConfig s = [] {
    bt::MtStreamConfig c;
    c.billet_length_mm = 100.0 * kFrames;
    c.flaws = bt::randomFlaws(6, c.billet_length_mm, c.face_width_mm, 3.0, 3);
    c.clutter.scratches = 20;
    c.clutter.clumps = 12;
    c.clutter.specks = 12;
    return c;
  }();
  return s;
}

const std::vector<bt::MtFrame>& frames() {
  static const std::vector<bt::MtFrame> f = bt::generateMtStream(streamConfig());
  return f;
}

void BM_FrameOnePassRead(benchmark::State& state) {
  const cv::Mat& img = frames()[0].image;
  for (auto _ : state) {
    std::uint64_t sum = 0;
    for (int r = 0; r < img.rows; ++r) {
      const unsigned char* p = img.ptr<unsigned char>(r);
      for (int c = 0; c < img.cols; ++c) sum += p[c];
    }
    benchmark::DoNotOptimize(sum);
  }
}

void BM_DetectFrame(benchmark::State& state) {
  const bt::MtStreamConfig& s = streamConfig();
  pipeline::DetectionCameraConfig cam;
  cam.x_origin_px = s.x_origin_px;
  cam.counts_per_mm = s.counts_per_mm;
  pipeline::FlawDetector det(pipeline::Face::kA, cam);
  std::int64_t k = 0;
  for (auto _ : state) {
    // The stream repeats its frames at ever later positions: the cost of a real stream.
    const auto& f = frames()[static_cast<size_t>(k % kFrames)];
    const auto count = static_cast<std::int64_t>(k * s.step_mm * s.counts_per_mm);
    const auto rep = det.push(f.image, count);
    if (rep.status != pipeline::FrameStatus::kOk) {
      state.SkipWithError(rep.message.c_str());
      return;
    }
    benchmark::DoNotOptimize(det.takeFlaws());
    ++k;
  }
}

struct DescriptorCase {
  pipeline::DescriptorConfig cfg;
  pipeline::Descriptor d2d;
  pipeline::FaceGrid patch2d;
  bt::ObliqueView view;
  pipeline::PointCloud cloud;
  pipeline::FacePlaneView search;
};

const DescriptorCase& descriptorCase() {
  static const DescriptorCase c = [] {
    DescriptorCase d;
    const int n = pipeline::patchSamples(d.cfg);
    const bt::UvViewConfig uv;
    const int px = static_cast<int>(n * d.cfg.sample_mm / uv.mm_per_px) + 8;
    const cv::Mat img = bt::renderUvView(40.0, 500.0, px, px, uv, 9);
    pipeline::FaceToImage map;
    map.col0 = map.row0 = 0.5 * (px - 1);
    map.dcol_dacross = map.drow_dalong = 1.0 / uv.mm_per_px;
    d.patch2d = pipeline::sampleImage(img, map, n, n, d.cfg.sample_mm);
    d.d2d = *pipeline::computeDescriptor(d.patch2d, d.cfg);
    bt::ObliqueViewConfig oc;
    oc.width = 1920;
    oc.height = 1200;
    d.view = bt::renderObliqueView(40.0, 500.0, oc, 9);
    std::vector<float> depth(static_cast<size_t>(oc.width) * oc.height, 0.6f);
    d.cloud = pipeline::cloudFromDepth(depth, oc.width, oc.height,
                                       {d.view.fx_px, d.view.fy_px, d.view.cx_px, d.view.cy_px});
    d.search.axis_across = d.view.axis_across;
    d.search.axis_along = d.view.axis_along;
    d.search.origin = d.view.start_cam_m + 1e-3 * (2.0 * d.view.axis_across);
    return d;
  }();
  return c;
}

void BM_DescriptorMatchInWindow(benchmark::State& state) {
  const DescriptorCase& c = descriptorCase();
  for (auto _ : state) {
    const auto loc = pipeline::locateByDescriptor(c.d2d, c.search, c.view.intensity, c.cloud, c.cfg);
    benchmark::DoNotOptimize(loc.point_cam_m);
  }
}

// The same match with the refinement by the fine D off (descriptor.refine_grid = 0): the
// baseline of what the refinement costs.
void BM_DescriptorMatchCoarseOnly(benchmark::State& state) {
  const DescriptorCase& c = descriptorCase();
  pipeline::DescriptorConfig coarse = c.cfg;
  coarse.refine_grid = 0;
  for (auto _ : state) {
    const auto loc = pipeline::locateByDescriptor(c.d2d, c.search, c.view.intensity, c.cloud, coarse);
    benchmark::DoNotOptimize(loc.point_cam_m);
  }
}

void BM_OpenCvSiftMatchInWindow(benchmark::State& state) {
  const DescriptorCase& c = descriptorCase();
  const pipeline::PinholeIntrinsics k{c.view.fx_px, c.view.fy_px, c.view.cx_px, c.view.cy_px};
  for (auto _ : state) {
    const auto region = pipeline::sampleOblique(c.view.intensity, k, c.search,
                                                pipeline::searchSamplesAcross(c.cfg),
                                                pipeline::searchSamplesAlong(c.cfg), c.cfg.sample_mm);
    const auto m = pipeline::matchSiftBaseline(c.patch2d, region, c.cfg);
    benchmark::DoNotOptimize(m.distance);
  }
}

BENCHMARK(BM_FrameOnePassRead)->Unit(benchmark::kMillisecond)->Repetitions(15)->ReportAggregatesOnly(true);
BENCHMARK(BM_DetectFrame)->Unit(benchmark::kMillisecond)->Repetitions(15)->ReportAggregatesOnly(true);
BENCHMARK(BM_DescriptorMatchInWindow)->Unit(benchmark::kMillisecond)->Repetitions(15)->ReportAggregatesOnly(true);
BENCHMARK(BM_DescriptorMatchCoarseOnly)->Unit(benchmark::kMillisecond)->Repetitions(15)->ReportAggregatesOnly(true);
BENCHMARK(BM_OpenCvSiftMatchInWindow)->Unit(benchmark::kMillisecond)->Repetitions(15)->ReportAggregatesOnly(true);

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  frames();
  descriptorCase();  // generate once, outside the timings
  bench::MedianReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  auto& m = reporter.median_ms;
  std::printf("\nmachine: %s, %u hardware threads\n", bench::cpuModel().c_str(),
              std::thread::hardware_concurrency());
  std::printf("frame: 1936 x 1216 Mono8; search window +-%.0f x +-%.0f mm at %.1f mm\n",
              descriptorCase().cfg.search_half_across_mm, descriptorCase().cfg.search_half_along_mm,
              descriptorCase().cfg.sample_mm);
  std::printf("median_ms one_pass_read=%.3f detect=%.3f descriptor_match=%.3f opencv_sift_match=%.3f\n",
              m["BM_FrameOnePassRead"], m["BM_DetectFrame"], m["BM_DescriptorMatchInWindow"],
              m["BM_OpenCvSiftMatchInWindow"]);
  if (m["BM_FrameOnePassRead"] > 0)
    std::printf("ratio detect/one_pass_read=%.2f\n", m["BM_DetectFrame"] / m["BM_FrameOnePassRead"]);
  if (m["BM_DescriptorMatchCoarseOnly"] > 0)
    std::printf("ratio sift_like/sift_like_coarse_only=%.3f (coarse only: %.3f ms)\n",
                m["BM_DescriptorMatchInWindow"] / m["BM_DescriptorMatchCoarseOnly"], m["BM_DescriptorMatchCoarseOnly"]);
  if (m["BM_DescriptorMatchInWindow"] > 0)
    std::printf("ratio opencv_sift/sift_like=%.2f\n",
                m["BM_OpenCvSiftMatchInWindow"] / m["BM_DescriptorMatchInWindow"]);
  std::printf("peak_rss_mb=%.1f\n", bench::peakRssMb());
  return 0;
}
