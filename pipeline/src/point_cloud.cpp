#include "pipeline/point_cloud.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <limits>

namespace billetmark::pipeline {

namespace {
const Eigen::Vector3f kInvalid = Eigen::Vector3f::Constant(std::numeric_limits<float>::quiet_NaN());
}  // namespace

std::string PinholeIntrinsics::validate() const {
  if (!(fx_px > 0.0) || !std::isfinite(fx_px)) return "fx_px must be a positive number";
  if (!(fy_px > 0.0) || !std::isfinite(fy_px)) return "fy_px must be a positive number";
  if (!std::isfinite(cx_px)) return "cx_px must be finite";
  if (!std::isfinite(cy_px)) return "cy_px must be finite";
  return {};
}

std::size_t countValid(const PointCloud& cloud) {
  return static_cast<std::size_t>(
      std::count_if(cloud.points.begin(), cloud.points.end(), isValidPoint));
}

namespace {
/// Organized cloud of a depth image, one pass: depth_at(i) is pixel i's depth in metres
/// (non-finite or non-positive: no return).
template <typename DepthAt>
PointCloud backProject(int width, int height, const PinholeIntrinsics& k, DepthAt&& depth_at) {
  PointCloud cloud;
  cloud.width = width;
  cloud.height = height;
  cloud.intrinsics = k;
  const std::size_t n = static_cast<std::size_t>(std::max(width, 0)) * static_cast<std::size_t>(std::max(height, 0));
  cloud.points.resize(n);
  std::vector<float> rx(static_cast<std::size_t>(std::max(width, 0)));
  for (int u = 0; u < width; ++u) rx[static_cast<std::size_t>(u)] = static_cast<float>((u - k.cx_px) / k.fx_px);
  Eigen::Vector3f* out = cloud.points.data();
  for (int v = 0; v < height; ++v) {
    const float ry = static_cast<float>((v - k.cy_px) / k.fy_px);
    const std::size_t row = static_cast<std::size_t>(v) * static_cast<std::size_t>(width);
    for (int u = 0; u < width; ++u) {
      const std::size_t i = row + static_cast<std::size_t>(u);
      const float z = depth_at(i);
      out[i] = (z > 0.0f && std::isfinite(z)) ? Eigen::Vector3f(rx[static_cast<std::size_t>(u)] * z, ry * z, z) : kInvalid;
    }
  }
  return cloud;
}
}  // namespace

PointCloud cloudFromDepth(const std::vector<float>& depth_m, int width, int height,
                          const PinholeIntrinsics& k) {
  if (width < 0 || height < 0 || depth_m.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height)) return {};
  return backProject(width, height, k, [&](std::size_t i) { return depth_m[i]; });
}

PointCloud cloudFromZ16(const std::vector<std::uint16_t>& depth, int width, int height,
                        double depth_scale_m, const PinholeIntrinsics& k) {
  if (width < 0 || height < 0 || depth.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height)) return {};
  const float scale = static_cast<float>(depth_scale_m);
  return backProject(width, height, k, [&](std::size_t i) { return static_cast<float>(depth[i]) * scale; });
}

namespace {
PinholeIntrinsics scaledIntrinsics(const PinholeIntrinsics& k, int step) {
  const double s = static_cast<double>(step);
  return {k.fx_px / s, k.fy_px / s, k.cx_px / s, k.cy_px / s};
}
}  // namespace

PointCloud cloudFromZ16(const std::vector<std::uint16_t>& depth, int width, int height, double depth_scale_m,
                        const PinholeIntrinsics& k, int step) {
  if (step <= 1) return cloudFromZ16(depth, width, height, depth_scale_m, k);
  if (width < 0 || height < 0 || depth.size() != static_cast<std::size_t>(width) * static_cast<std::size_t>(height)) return {};
  const int w = (width + step - 1) / step, h = (height + step - 1) / step;
  const float scale = static_cast<float>(depth_scale_m);
  return backProject(w, h, scaledIntrinsics(k, step), [&](std::size_t i) {
    const std::size_t r = i / static_cast<std::size_t>(w), c = i % static_cast<std::size_t>(w);
    return static_cast<float>(depth[r * step * static_cast<std::size_t>(width) + c * step]) * scale;
  });
}

PointCloud decimated(const PointCloud& cloud, int step) {
  if (step <= 1 || !cloud.organized()) return cloud;
  PointCloud out;
  out.width = (cloud.width + step - 1) / step;
  out.height = (cloud.height + step - 1) / step;
  if (cloud.intrinsics) out.intrinsics = scaledIntrinsics(*cloud.intrinsics, step);
  out.points.reserve(static_cast<std::size_t>(out.width) * static_cast<std::size_t>(out.height));
  for (int r = 0; r < cloud.height; r += step)
    for (int c = 0; c < cloud.width; c += step) out.points.push_back(cloud.at(r, c));
  return out;
}

std::optional<PinholeIntrinsics> fitIntrinsics(const PointCloud& cloud, double max_rms_px) {
  if (!cloud.organized()) return std::nullopt;
  // Least squares on a regular sample: u = cx + fx (x/z), v = cy + fy (y/z).
  const int step = std::max(1, static_cast<int>(std::sqrt(cloud.size() / 4000.0)));
  Eigen::Matrix2d Au = Eigen::Matrix2d::Zero(), Av = Eigen::Matrix2d::Zero();
  Eigen::Vector2d bu = Eigen::Vector2d::Zero(), bv = Eigen::Vector2d::Zero();
  std::vector<Eigen::Vector4d> samples;  // (x/z, u, y/z, v)
  for (int v = 0; v < cloud.height; v += step) {
    for (int u = 0; u < cloud.width; u += step) {
      const Eigen::Vector3f& p = cloud.at(v, u);
      if (!isValidPoint(p) || !(p.z() > 0.0f)) continue;
      const double a = p.x() / p.z(), b = p.y() / p.z();
      Au += Eigen::Vector2d(a, 1.0) * Eigen::Vector2d(a, 1.0).transpose();
      bu += Eigen::Vector2d(a, 1.0) * u;
      Av += Eigen::Vector2d(b, 1.0) * Eigen::Vector2d(b, 1.0).transpose();
      bv += Eigen::Vector2d(b, 1.0) * v;
      samples.emplace_back(a, u, b, v);
    }
  }
  if (samples.size() < 50) return std::nullopt;
  if (std::abs(Au.determinant()) < 1e-12 || std::abs(Av.determinant()) < 1e-12) return std::nullopt;
  const Eigen::Vector2d su = Au.ldlt().solve(bu), sv = Av.ldlt().solve(bv);
  double sq = 0.0;
  for (const auto& s : samples) {
    const double eu = su(0) * s(0) + su(1) - s(1), ev = sv(0) * s(2) + sv(1) - s(3);
    sq += eu * eu + ev * ev;
  }
  const double rms = std::sqrt(sq / (2.0 * samples.size()));
  if (!(rms <= max_rms_px)) return std::nullopt;
  PinholeIntrinsics k{su(0), sv(0), su(1), sv(1)};
  if (!k.validate().empty()) return std::nullopt;
  return k;
}

PointCloud organize(const PointCloud& cloud) {
  if (cloud.organized()) return cloud;
  // Angular extent of the valid points as seen from the origin (the camera).
  double amin = std::numeric_limits<double>::infinity(), amax = -amin, bmin = amin, bmax = -amin;
  std::size_t n = 0;
  for (const auto& p : cloud.points) {
    if (!isValidPoint(p) || !(p.z() > 0.0f)) continue;
    const double a = p.x() / p.z(), b = p.y() / p.z();
    amin = std::min(amin, a), amax = std::max(amax, a);
    bmin = std::min(bmin, b), bmax = std::max(bmax, b);
    ++n;
  }
  PointCloud out;
  if (n < 4 || !(amax > amin) || !(bmax > bmin)) return out;
  // One pixel per point on average: the pitch that spreads n points over the angular area.
  const double pitch = std::sqrt((amax - amin) * (bmax - bmin) / static_cast<double>(n));
  const double f = 1.0 / pitch;
  const int width = std::clamp(static_cast<int>(std::ceil((amax - amin) * f)) + 1, 2, 20000);
  const int height = std::clamp(static_cast<int>(std::ceil((bmax - bmin) * f)) + 1, 2, 20000);
  PinholeIntrinsics k{f, f, -amin * f, -bmin * f};
  out.width = width;
  out.height = height;
  out.intrinsics = k;
  out.points.assign(static_cast<std::size_t>(width) * height, kInvalid);
  for (const auto& p : cloud.points) {
    if (!isValidPoint(p) || !(p.z() > 0.0f)) continue;
    const int u = static_cast<int>(std::lround(k.cx_px + f * p.x() / p.z()));
    const int v = static_cast<int>(std::lround(k.cy_px + f * p.y() / p.z()));
    if (u < 0 || v < 0 || u >= width || v >= height) continue;
    Eigen::Vector3f& cell = out.points[static_cast<std::size_t>(v) * width + u];
    if (!isValidPoint(cell) || p.z() < cell.z()) cell = p;  // the nearer surface wins
  }
  return out;
}

}  // namespace billetmark::pipeline
