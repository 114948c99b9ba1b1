#pragma once
// Exact geometry of the billet's surface as the twin has it: the rounded-corner square section,
// bent and twisted by deformBilletPoint (scene.hpp). Used by the twin's contacts and chalk, and
// usable by anyone who needs "where is the billet's surface" in B. Eigen only; SI.
//
// Section coordinates: a point of the straight billet in B, (x, z), measured from the centre
// axis c = centreAxisOffset(g): x' = x, z' = z - c.z. The square's own axes are
//   alpha = (x' + z') / sqrt 2   (face A at alpha = +L/2, the lower -X face at alpha = -L/2)
//   beta  = (z' - x') / sqrt 2   (face B at beta = +L/2, the lower +X face at beta = -L/2)
// and the corners are rounded with g.corner_radius_m.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <optional>

#include "sim/scene.hpp"

namespace billetmark::sim {

/// Mass properties of a straight billet of geometry g (rounded section, density), about its
/// centroid, in B axes: x and z transverse, y along the axis.
struct BilletMassProperties {
  double section_area_m2 = 0.0;
  double mass_kg = 0.0;
  Eigen::Vector3d centroid_in_b = Eigen::Vector3d::Zero();  ///< includes the bow's 2/3 shift, m
  Eigen::Vector3d inertia_kg_m2 = Eigen::Vector3d::Zero();  ///< principal (Ixx, Iyy, Izz), kg m^2
};
BilletMassProperties billetMassProperties(const BilletGeometry& g);

/// The deformation of the cross-section `along_m` behind the head: the straight section's point
/// p maps to rotation * (p - c) + c + offset (rotation about +Y_B by the twist; offset the bow
/// along +X_B). deformBilletPoint(g, p) equals this map at along = -p.y.
struct SectionMap {
  Eigen::Matrix3d rotation = Eigen::Matrix3d::Identity();
  Eigen::Vector3d centre = Eigen::Vector3d::Zero();  ///< centre axis point of the straight billet
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  Eigen::Vector3d toDeformed(const Eigen::Vector3d& p) const {
    return rotation * (p - centre) + centre + offset;
  }
  Eigen::Vector3d toStraight(const Eigen::Vector3d& q) const {
    return rotation.transpose() * (q - centre - offset) + centre;
  }
};
SectionMap sectionMap(const BilletGeometry& g, double along_m);

/// Signed distance (m, > 0 outside) from a point of the STRAIGHT billet's section (B, y ignored)
/// to the rounded square, with the outward unit normal in B at the closest surface point.
double sectionSignedDistance(const BilletGeometry& g, const Eigen::Vector3d& p_straight_b,
                             Eigen::Vector3d* outward_normal_b = nullptr);

/// First surface the ray origin + t * direction (B, t >= 0) enters on the deformed billet,
/// between the head (along 0) and the tail (along length); the end faces are not part of it.
struct BilletRayHit {
  double t = 0.0;                                    ///< ray parameter (|direction| units)
  Eigen::Vector3d point_b = Eigen::Vector3d::Zero();   ///< on the deformed surface, B, m
  Eigen::Vector3d normal_b = Eigen::Vector3d::Zero();  ///< outward unit normal, B
  double along_m = 0.0;                                ///< distance behind the head, m
  bool origin_inside = false;  ///< the origin is already inside the billet (t = 0, no point)
};
std::optional<BilletRayHit> raycastBillet(const BilletGeometry& g, const Eigen::Vector3d& origin_b,
                                          const Eigen::Vector3d& direction_b);

}  // namespace billetmark::sim
