#include "pipeline/marks.hpp"

#include <algorithm>
#include <opencv2/imgproc.hpp>

namespace billetmark::pipeline {

std::string MarkFinderConfig::validate() const {
  if (min_increase < 1) return "min_increase must be >= 1";
  if (min_area_px < 1) return "min_area_px must be >= 1";
  if (max_area_px < min_area_px) return "max_area_px must be >= min_area_px";
  return {};
}

MarkFinderResult findMarks(const cv::Mat& before, const cv::Mat& after, const DetectionCameraConfig& camera,
                           const MarkFinderConfig& config) {
  MarkFinderResult out;
  if (const std::string why = config.validate(); !why.empty()) {
    out.error = why;
    return out;
  }
  if (before.empty() || after.empty()) {
    out.error = "an empty frame";
    return out;
  }
  if (before.size() != after.size() || before.type() != after.type()) {
    out.error = "the frames differ in size or pixel type (" + std::to_string(before.cols) + "x" +
                std::to_string(before.rows) + " and " + std::to_string(after.cols) + "x" + std::to_string(after.rows) + ")";
    return out;
  }
  if (before.type() != CV_8UC1 && before.type() != CV_16UC1) {
    out.error = "frames must be 8- or 16-bit grey";
    return out;
  }
  // The gain in brightness, in 8-bit grey levels.
  cv::Mat a, b;
  const double scale = before.type() == CV_16UC1 ? 1.0 / 256.0 : 1.0;
  before.convertTo(b, CV_32F, scale);
  after.convertTo(a, CV_32F, scale);
  const cv::Mat gain = a - b;
  cv::Mat mask = gain >= static_cast<float>(config.min_increase);
  cv::Mat labels, stats, centroids;
  const int n = cv::connectedComponentsWithStats(mask, labels, stats, centroids, 8, CV_32S);
  std::vector<double> sw(static_cast<std::size_t>(n), 0.0), su(sw), sv(sw);
  for (int r = 0; r < labels.rows; ++r) {
    const int* l = labels.ptr<int>(r);
    const float* g = gain.ptr<float>(r);
    for (int c = 0; c < labels.cols; ++c) {
      if (l[c] <= 0) continue;
      const auto k = static_cast<std::size_t>(l[c]);
      sw[k] += g[c];
      su[k] += g[c] * c;
      sv[k] += g[c] * r;
    }
  }
  for (int k = 1; k < n; ++k) {
    const int area = stats.at<int>(k, cv::CC_STAT_AREA);
    if (area < config.min_area_px) {
      ++out.rejected_small;
      continue;
    }
    if (area > config.max_area_px) {
      ++out.rejected_large;
      continue;
    }
    Mark m;
    m.u_px = su[static_cast<std::size_t>(k)] / sw[static_cast<std::size_t>(k)];
    m.v_px = sv[static_cast<std::size_t>(k)] / sw[static_cast<std::size_t>(k)];
    m.area_px = area;
    m.x2d_mm = (camera.flip_columns ? camera.x_origin_px - m.u_px : m.u_px - camera.x_origin_px) * camera.mm_per_px;
    out.marks.push_back(m);
  }
  std::sort(out.marks.begin(), out.marks.end(), [](const Mark& p, const Mark& q) { return p.x2d_mm < q.x2d_mm; });
  return out;
}

}  // namespace billetmark::pipeline
