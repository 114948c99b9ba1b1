#pragma once
// Planes and the face names shared by face extraction, projection and the line.

#include <Eigen/Core>

namespace billetmark::pipeline {

/// The two upper faces of a billet carried ridge-up: A on the -x_3d side, B on the +x_3d side.
enum class Face { kA, kB };
inline const char* toString(Face f) { return f == Face::kA ? "A" : "B"; }

/// Plane normal . p + offset_m = 0, normal unit length and pointing toward the camera (z < 0).
struct Plane {
  Eigen::Vector3d normal = Eigen::Vector3d(0.0, 0.0, -1.0);
  double offset_m = 0.0;

  double signedDistance(const Eigen::Vector3d& p) const { return normal.dot(p) + offset_m; }
  /// z of the plane at (x, y); NaN when the plane is parallel to z.
  double zAt(double x_m, double y_m) const;
};

/// Least-squares plane through points (PCA of the scatter); normal oriented toward the camera.
/// Inputs are sums accumulated by PlaneAccumulator to keep the hot loops allocation-free.
struct PlaneAccumulator {
  double n = 0.0;
  Eigen::Vector3d sum = Eigen::Vector3d::Zero();
  Eigen::Matrix3d sum_outer = Eigen::Matrix3d::Zero();

  void add(const Eigen::Vector3d& p) {
    n += 1.0;
    sum += p;
    sum_outer += p * p.transpose();
  }
  /// Fitted plane; false when fewer than 3 points or the scatter is degenerate.
  bool fit(Plane& plane) const;
};

}  // namespace billetmark::pipeline
