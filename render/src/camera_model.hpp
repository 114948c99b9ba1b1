#pragma once
// Projection helpers shared by configuration checks, rendering and ground truth, so the truth is
// computed with exactly the model the renderer draws with.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>

#include "sim/analytic_cloud.hpp"

namespace billetmark::render::detail {

/// Radial distortion r_d = r (1 + k1 r^2 + k2 r^4), frozen beyond r_clamp (there the factor is
/// the one at r_clamp, so the mapping stays monotonic far outside the image).
struct RadialDistortion {
  double k1 = 0.0;
  double k2 = 0.0;
  double r_clamp = std::numeric_limits<double>::infinity();

  double factorSquared(double r2) const {
    if (r2 > r_clamp * r_clamp) r2 = r_clamp * r_clamp;
    return 1.0 + k1 * r2 + k2 * r2 * r2;
  }
  /// Normalized undistorted (x, y) -> normalized distorted.
  Eigen::Vector2d apply(const Eigen::Vector2d& xy) const { return xy * factorSquared(xy.squaredNorm()); }

  /// Largest radius below which r_d(r) increases (first zero of 1 + 3 k1 r^2 + 5 k2 r^4).
  static double monotonicLimit(double k1, double k2) {
    double best = std::numeric_limits<double>::infinity();
    if (k2 == 0.0) {
      if (k1 < 0.0) best = std::sqrt(-1.0 / (3.0 * k1));
      return best;
    }
    const double a = 5.0 * k2;
    const double b = 3.0 * k1;
    const double disc = b * b - 4.0 * a;
    if (disc < 0.0) return best;
    const double sq = std::sqrt(disc);
    for (const double s : {(-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)}) {
      if (s > 0.0) best = std::min(best, std::sqrt(s));
    }
    return best;
  }

  /// Undistorted radius of distorted radius rd (Newton on the unclamped model), or NaN when rd
  /// is not reached below the monotonic limit.
  static double undistortRadius(double k1, double k2, double rd) {
    const double limit = monotonicLimit(k1, k2);
    auto f = [&](double r) { return r * (1.0 + k1 * r * r + k2 * r * r * r * r); };
    if (std::isfinite(limit) && f(limit) <= rd) return std::numeric_limits<double>::quiet_NaN();
    double r = rd;
    for (int i = 0; i < 60; ++i) {
      const double r2 = r * r;
      const double fr = r * (1.0 + k1 * r2 + k2 * r2 * r2) - rd;
      const double d = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2;
      if (d <= 0.0) break;
      const double step = fr / d;
      r -= step;
      if (std::isfinite(limit)) r = std::min(r, limit);
      r = std::max(r, 0.0);
      if (std::abs(step) < 1e-15) break;
    }
    return r;
  }

  /// Normalized distorted radius of the image corner farthest from the principal point.
  static double cornerRadius(const sim::CameraIntrinsics& k) {
    double best = 0.0;
    for (const double u : {-0.5, k.width - 0.5}) {
      for (const double v : {-0.5, k.height - 0.5}) {
        const double x = (u - k.cx_px) / k.fx_px;
        const double y = (v - k.cy_px) / k.fy_px;
        best = std::max(best, std::sqrt(x * x + y * y));
      }
    }
    return best;
  }

  /// The model of a camera: clamp 25 % beyond the undistorted corner radius (within the
  /// monotonic range). Requires valid intrinsics and a distortion that does not fold in the image.
  static RadialDistortion forCamera(const sim::CameraIntrinsics& k, double k1, double k2) {
    RadialDistortion d;
    d.k1 = k1;
    d.k2 = k2;
    if (k1 == 0.0 && k2 == 0.0) return d;
    const double limit = monotonicLimit(k1, k2);
    const double r_corner = undistortRadius(k1, k2, cornerRadius(k));
    double clamp = 1.25 * r_corner;
    if (std::isfinite(limit)) clamp = std::min(clamp, 0.5 * (r_corner + limit));
    d.r_clamp = clamp;
    return d;
  }
};

}  // namespace billetmark::render::detail
