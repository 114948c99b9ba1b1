#pragma once
// The billet's surface as a 2D sheet: a point is (perimeter_m, along_m), where along_m is the
// distance behind the head and perimeter_m runs once round the cross-section in [0, 4 L):
//   [0, L)    face B, perimeter_m = across_m of face B (from its -X_W corner up to the ridge)
//   [L, 2L)   face A, perimeter_m = L + across_m of face A (from the ridge down to the +X corner)
//   [2L, 3L)  the lower face on the +X side, from the +X corner down to the bottom corner
//   [3L, 4L)  the lower face on the -X side, from the bottom corner up to the -X corner
// On the flat part of a face this is the face's across coordinate of sim/scene.hpp; across a
// rounded corner (radius r) the arc spans [kL - r, kL + r] uniformly in angle, so the sheet is
// continuous all round. The surface texture, the clutter and the decals live on this sheet,
// which is why both cameras see them at the same place on the billet.
//
// Eigen only; B frame (sim/scene.hpp); SI.

#include <Eigen/Core>

#include "sim/scene.hpp"

namespace billetmark::render {

/// What part of the cross-section a perimeter coordinate is on.
enum class SurfaceRegion : int {
  kFaceB = 0,         ///< flat part of face B
  kFaceA = 1,         ///< flat part of face A
  kLowerPlusX = 2,    ///< flat part of the lower face on the +X side
  kLowerMinusX = 3,   ///< flat part of the lower face on the -X side
  kCornerRidge = 4,   ///< rounded corner between B and A (the ridge)
  kCornerPlusX = 5,   ///< between A and the lower +X face
  kCornerBottom = 6,  ///< between the two lower faces
  kCornerMinusX = 7,  ///< between the lower -X face and B
};

/// Perimeter length 4 L (the sheet's period).
double perimeterLength(const sim::BilletGeometry& g);

/// perimeter_m of a point across_m on `face` (A or B).
double perimeterOf(const sim::BilletGeometry& g, sim::BilletFace face, double across_m);

/// Region of perimeter_m (taken modulo 4 L).
SurfaceRegion regionAt(const sim::BilletGeometry& g, double perimeter_m);

/// Point (and outward unit normal) of the straight billet, B frame.
Eigen::Vector3d straightSurfacePoint(const sim::BilletGeometry& g, double perimeter_m,
                                     double along_m, Eigen::Vector3d* normal = nullptr);

/// Point (and outward unit normal) of the bent and twisted billet (sim::deformBilletPoint), B.
/// The normal follows the twist; the bow's slope (bow / length) is neglected for it.
Eigen::Vector3d surfacePoint(const sim::BilletGeometry& g, double perimeter_m, double along_m,
                             Eigen::Vector3d* normal = nullptr);

/// Inverse: the sheet coordinates of the surface point nearest to `p_billet` (B frame, on or
/// near the deformed surface). The deformation is undone first (exactly for twist, bow).
/// perimeter_m is returned in [-L, 3L): faces B and A at [0, 2L] without a wrap, the seam on the
/// bottom corner (the range the renderer's meshes use).
Eigen::Vector2d surfaceCoordOf(const sim::BilletGeometry& g, const Eigen::Vector3d& p_billet);

}  // namespace billetmark::render
