#include "pipeline/geometry.hpp"

#include <Eigen/Eigenvalues>
#include <cmath>
#include <limits>

namespace billetmark::pipeline {

double Plane::zAt(double x_m, double y_m) const {
  if (std::abs(normal.z()) < 1e-12) return std::numeric_limits<double>::quiet_NaN();
  return -(offset_m + normal.x() * x_m + normal.y() * y_m) / normal.z();
}

bool PlaneAccumulator::fit(Plane& plane) const {
  if (n < 3.0) return false;
  const Eigen::Vector3d mean = sum / n;
  const Eigen::Matrix3d cov = sum_outer / n - mean * mean.transpose();
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(cov);
  if (eig.info() != Eigen::Success) return false;
  // Eigenvalues ascend: the plane must be thin in one direction and wide in the other two.
  const Eigen::Vector3d ev = eig.eigenvalues();
  if (!(ev(1) > 0.0) || ev(0) > 0.25 * ev(1)) return false;
  Eigen::Vector3d normal = eig.eigenvectors().col(0).normalized();
  if (normal.z() > 0.0) normal = -normal;  // toward the camera, which looks along +z
  plane.normal = normal;
  plane.offset_m = -normal.dot(mean);
  return true;
}

}  // namespace billetmark::pipeline
