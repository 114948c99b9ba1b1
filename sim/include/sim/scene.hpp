#pragma once
// What the twin's world contains, in the billet's own frame: shared by the physics (sim/), the
// renderer (render/) and the line's ground truth. Eigen only; SI inside (m, rad).
//
// Frames (shared/DESIGN.md, "Units and frames"):
// - World W: +Y along travel, +Z up, +X = Y x Z. Origin at the 2D detection station's reference
//   plane on the roller table's centre line.
// - Billet B: origin at the head (front end) on the ridge; axes parallel to W when the billet lies
//   unperturbed. A point `along_m` behind the head has B y = -along_m. Carried ridge-up: face A is
//   the upper face on the +X side (outward normal (1, 0, 1) / sqrt 2), face B the upper face on the
//   -X side (outward normal (-1, 0, 1) / sqrt 2).
// - Across-face coordinate `across_m` (the s of the metrics, and x_2d of Eq. 5 with the default
//   reference edge): the distance along the face from its edge on the -X_W side, i.e. from the
//   edge with the larger x_3d in the 3D camera (x_3d = -X_W). On face A that edge is the ridge, on
//   face B the outer (lower) corner. So across_m grows toward +X_W on both faces.

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace billetmark::sim {

enum class BilletFace : std::uint8_t { kA = 0, kB = 1 };
inline const char* toString(BilletFace f) { return f == BilletFace::kA ? "A" : "B"; }

/// The billet as made: a square bar with rounded corners, optionally bent (bow) and twisted.
struct BilletGeometry {
  double width_m = 0.140;          ///< side L of the square, m
  double length_m = 14.0;          ///< head to tail, m
  double corner_radius_m = 0.004;  ///< radius of the four rounded corners, m
  double density_kg_m3 = 7850.0;   ///< steel
  double bow_m = 0.0;              ///< lateral (+X_B) sag at mid-length of a circular bow, m
  double twist_rad_per_m = 0.0;    ///< twist about the centre axis per metre of length, rad/m
  std::uint64_t texture_seed = 1;  ///< fixes the procedural surface texture of this billet
};

/// Where the centre axis lies in B: L / sqrt 2 below the ridge.
inline Eigen::Vector3d centreAxisOffset(const BilletGeometry& g) {
  return {0.0, 0.0, -g.width_m / std::sqrt(2.0)};
}

/// A point on the flat part of `face`, `across_m` from the face's reference edge (see the top of
/// this file), `along_m` behind the head, on the straight (undeformed) billet, in B.
inline Eigen::Vector3d facePointStraight(const BilletGeometry& g, BilletFace face, double across_m,
                                         double along_m) {
  const double r2 = std::sqrt(2.0);
  if (face == BilletFace::kA) return {across_m / r2, -along_m, -across_m / r2};
  const double from_ridge = g.width_m - across_m;
  return {-from_ridge / r2, -along_m, -from_ridge / r2};
}

/// Outward unit normal of `face` on the straight billet, in B.
inline Eigen::Vector3d faceNormalStraight(BilletFace face) {
  const double r2 = std::sqrt(2.0);
  return face == BilletFace::kA ? Eigen::Vector3d(1.0 / r2, 0.0, 1.0 / r2)
                                : Eigen::Vector3d(-1.0 / r2, 0.0, 1.0 / r2);
}

/// Maps a point of the straight billet (B) to the bent and twisted one (B). The twist turns each
/// cross-section about the centre axis by twist_rad_per_m * along; the bow moves it along +X_B
/// by bow_m * (1 - (2 along / length - 1)^2) (a parabola through zero at both ends). Identity
/// when both are zero.
inline Eigen::Vector3d deformBilletPoint(const BilletGeometry& g, const Eigen::Vector3d& p) {
  if (g.bow_m == 0.0 && g.twist_rad_per_m == 0.0) return p;
  const double along = -p.y();
  const Eigen::Vector3d c = centreAxisOffset(g);
  const double a = g.twist_rad_per_m * along;
  const double dx = p.x() - c.x();
  const double dz = p.z() - c.z();
  // Rotation about +Y_B by a: x' = c x + s z, z' = -s x + c z.
  const double x = c.x() + std::cos(a) * dx + std::sin(a) * dz;
  const double z = c.z() - std::sin(a) * dx + std::cos(a) * dz;
  const double t = g.length_m > 0.0 ? 2.0 * along / g.length_m - 1.0 : 0.0;
  return {x + g.bow_m * (1.0 - t * t), p.y(), z};
}

/// A surface flaw as the plant has it: a straight line parallel to the billet's axis on one of
/// the two upper faces. Its MT indication (the fluorescent particle line) may be broken into
/// dashes; after cleaning, only a faint crack is left for the 3D camera's own light.
struct FlawLine {
  int id = 0;
  BilletFace face = BilletFace::kA;
  double across_m = 0.070;   ///< across-face position of the line's centre, m
  double start_m = 1.0;      ///< distance of its start (head side) behind the head, m
  double length_m = 0.200;   ///< along the billet, m
  double width_m = 0.001;    ///< width of the indication, m
  double contrast = 1.0;     ///< fluorescence relative to the camera's nominal flaw brightness
  double dash_period_m = 0.0;   ///< 0: continuous; else the indication repeats every this, m
  double dash_duty = 1.0;       ///< share of each period that fluoresces, 0..1
};

/// Chalk the manipulator left on the billet: a polyline of contact points in B (deformed billet
/// surface), with the chalk's width. Dots are strokes of one point.
struct ChalkStroke {
  int flaw_id = -1;                     ///< the flaw it marks, or -1 (calibration dot, test)
  double width_m = 0.008;               ///< chalk line width, m
  std::vector<Eigen::Vector3d> points;  ///< contact points on the billet, B frame, m
};

}  // namespace billetmark::sim
