#pragma once
// Helpers shared by the twin's tests: short lines and billets that keep each test fast, and the
// pose of a billet relative to its nominal seat.

#include <Eigen/Geometry>
#include <cmath>

#include "sim/twin.hpp"

namespace billetmark::sim::testing {

constexpr double kPi = 3.14159265358979323846;
inline double deg(double x) { return x * kPi / 180.0; }

/// The default line, unperturbed, with the default physics.
inline TwinConfig quietConfig() { return TwinConfig{}; }

inline BilletGeometry billetOfLength(double length_m) {
  BilletGeometry g;
  g.length_m = length_m;
  return g;
}

/// Nominal ridge height of a billet of width L seated in the nominal grooves.
inline double nominalRidgeZ(const TwinConfig& c, const BilletGeometry& g) {
  return c.line.pass_line_z_m + std::sqrt(2.0) * g.width_m;
}

/// Roll (right-handed about +Y), pitch (about +X), yaw (about +Z) of T_world_billet, read as
/// small angles from the rotation's columns (the billet's axes in the world).
struct PoseAngles {
  double roll_rad, pitch_rad, yaw_rad;
};
inline PoseAngles angles(const Eigen::Isometry3d& T) {
  const Eigen::Matrix3d R = T.linear();
  return {std::atan2(-R(2, 0), R(0, 0)), std::atan2(R(2, 1), R(1, 1)), std::atan2(-R(0, 1), R(1, 1))};
}

/// Pose of a billet's section `along_m` behind the head, read as the ridge line's lateral and
/// height offset there and the billet's roll and yaw.
struct SectionPose {
  double lateral_m, height_m, roll_rad, yaw_rad;
};
inline SectionPose sectionPose(const Eigen::Isometry3d& T, double along_m) {
  const Eigen::Vector3d p = T * Eigen::Vector3d(0.0, -along_m, 0.0);
  const PoseAngles a = angles(T);
  return {p.x(), p.z(), a.roll_rad, a.yaw_rad};
}

/// Lateral (X) and height (Z) of the billet's ridge line where it crosses world Y = y.
inline Eigen::Vector2d ridgeAtY(const Eigen::Isometry3d& T, double y) {
  const Eigen::Vector3d o = T.translation();
  const Eigen::Vector3d dir = T.linear().col(1);  // +Y_B
  const double s = (y - o.y()) / dir.y();
  const Eigen::Vector3d p = o + s * dir;
  return {p.x(), p.z()};
}

}  // namespace billetmark::sim::testing
