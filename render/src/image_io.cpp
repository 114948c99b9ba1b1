#include "render/image_io.hpp"

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <algorithm>
#include <cmath>

namespace billetmark::render {
namespace {

std::string write(const std::string& path, const cv::Mat& m) {
  try {
    if (!cv::imwrite(path, m)) return "could not write " + path;
  } catch (const cv::Exception& e) {
    return "could not write " + path + ": " + e.what();
  }
  return "";
}

}  // namespace

std::string writeMtPng(const std::string& path, const MtImage& image) {
  if (!image.error.empty() || image.width <= 0) return "the image is empty: " + image.error;
  if (image.format == PixelFormat::kMono8) {
    const cv::Mat m(image.height, image.width, CV_8UC1, const_cast<std::uint8_t*>(image.mono8.data()));
    return write(path, m);
  }
  const cv::Mat m(image.height, image.width, CV_16UC1, const_cast<std::uint16_t*>(image.mono16.data()));
  return write(path, m);
}

std::string writeMtPngForViewing(const std::string& path, const MtImage& image) {
  if (image.format == PixelFormat::kMono8) return writeMtPng(path, image);
  if (!image.error.empty() || image.width <= 0) return "the image is empty: " + image.error;
  cv::Mat m(image.height, image.width, CV_16UC1);
  const int shift = 16 - image.bit_depth;
  for (int v = 0; v < image.height; ++v) {
    auto* row = m.ptr<std::uint16_t>(v);
    for (int u = 0; u < image.width; ++u) {
      row[u] = static_cast<std::uint16_t>(image.mono16[static_cast<std::size_t>(v) * image.width + u] << shift);
    }
  }
  return write(path, m);
}

std::string writeZ16Png(const std::string& path, const DepthCapture& c) {
  if (!c.error.empty() || c.depth_z16.empty()) return "the capture is empty: " + c.error;
  const cv::Mat m(c.intrinsics.height, c.intrinsics.width, CV_16UC1, const_cast<std::uint16_t*>(c.depth_z16.data()));
  return write(path, m);
}

std::string writeIntensityPng(const std::string& path, const DepthCapture& c) {
  if (!c.error.empty() || c.intensity.empty()) return "the capture is empty: " + c.error;
  const cv::Mat m(c.intrinsics.height, c.intrinsics.width, CV_8UC1, const_cast<std::uint8_t*>(c.intensity.data()));
  return write(path, m);
}

std::string writeDepthPreviewPng(const std::string& path, const DepthCapture& c, double near_m, double far_m) {
  if (!c.error.empty() || c.depth_z16.empty()) return "the capture is empty: " + c.error;
  if (!(far_m > near_m)) return "far_m must be > near_m";
  cv::Mat m(c.intrinsics.height, c.intrinsics.width, CV_8UC3);
  for (int v = 0; v < m.rows; ++v) {
    auto* row = m.ptr<cv::Vec3b>(v);
    for (int u = 0; u < m.cols; ++u) {
      const std::uint16_t z = c.depth_z16[static_cast<std::size_t>(v) * m.cols + u];
      if (z == 0) {
        row[u] = cv::Vec3b(0, 0, 0);
        continue;
      }
      const double t = std::clamp((z * c.depth_scale_m - near_m) / (far_m - near_m), 0.0, 1.0);
      // A perceptual-ish ramp: near warm, far cool (BGR).
      const double r = std::clamp(1.5 - std::abs(4.0 * t - 1.0), 0.0, 1.0);
      const double g = std::clamp(1.5 - std::abs(4.0 * t - 2.0), 0.0, 1.0);
      const double b = std::clamp(1.5 - std::abs(4.0 * t - 3.0), 0.0, 1.0);
      row[u] = cv::Vec3b(static_cast<std::uint8_t>(255 * b), static_cast<std::uint8_t>(255 * g),
                         static_cast<std::uint8_t>(255 * r));
    }
  }
  return write(path, m);
}

}  // namespace billetmark::render
