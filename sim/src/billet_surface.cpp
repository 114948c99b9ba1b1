#include "sim/billet_surface.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace billetmark::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kInf = std::numeric_limits<double>::infinity();
const double kSqrt2 = std::sqrt(2.0);

/// Section point (x, z of B, straight billet) to the square's own axes (alpha, beta).
Eigen::Vector2d toSquare(const BilletGeometry& g, const Eigen::Vector3d& p) {
  const double x = p.x();
  const double z = p.z() - centreAxisOffset(g).z();
  return {(x + z) / kSqrt2, (z - x) / kSqrt2};
}

/// A direction in the square's axes back to B (x, z; y = 0).
Eigen::Vector3d fromSquareDirection(const Eigen::Vector2d& n) {
  return {(n.x() - n.y()) / kSqrt2, 0.0, (n.x() + n.y()) / kSqrt2};
}

double sign(double x) { return x < 0.0 ? -1.0 : 1.0; }

struct SquareHit {
  double t = 0.0;
  Eigen::Vector2d normal = Eigen::Vector2d::Zero();
  bool origin_inside = false;
};

/// First entry of the 2D ray o + t d (t >= 0) into the rounded square |alpha|, |beta| <= h with
/// corner radius r. Convex: enter the sharp square, and if that happens in a corner cell, the
/// ray either meets the corner's arc inside the cell or misses the shape altogether.
bool castRoundedSquare(double h, double r, const Eigen::Vector2d& o, const Eigen::Vector2d& d,
                       SquareHit& hit) {
  const double a = h - r;
  double t_in = -kInf;
  double t_out = kInf;
  int entry_axis = -1;
  for (int i = 0; i < 2; ++i) {
    if (d[i] == 0.0) {
      if (std::abs(o[i]) > h) return false;
      continue;
    }
    double t0 = (-h - o[i]) / d[i];
    double t1 = (h - o[i]) / d[i];
    if (t0 > t1) std::swap(t0, t1);
    if (t0 > t_in) {
      t_in = t0;
      entry_axis = i;
    }
    t_out = std::min(t_out, t1);
  }
  if (t_out < std::max(t_in, 0.0)) return false;
  const double t_start = std::max(t_in, 0.0);
  const Eigen::Vector2d p = o + t_start * d;
  const bool in_corner_cell = r > 0.0 && std::abs(p.x()) > a && std::abs(p.y()) > a;
  if (!in_corner_cell) {
    if (t_in < 0.0) {  // the origin is inside the sharp square and not in a corner cell: inside
      hit.t = 0.0;
      hit.origin_inside = true;
      return true;
    }
    hit.t = t_in;
    hit.normal = Eigen::Vector2d::Zero();
    hit.normal[entry_axis] = sign(p[entry_axis]);
    return true;
  }
  const Eigen::Vector2d c(sign(p.x()) * a, sign(p.y()) * a);
  const Eigen::Vector2d oc = o - c;
  if ((o - c).norm() <= r && t_in < 0.0) {  // origin inside the corner's disc: inside
    hit.t = 0.0;
    hit.origin_inside = true;
    return true;
  }
  const double A = d.squaredNorm();
  const double B = oc.dot(d);
  const double C = oc.squaredNorm() - r * r;
  const double disc = B * B - A * C;
  if (disc < 0.0) return false;
  const double t = (-B - std::sqrt(disc)) / A;
  if (t < t_start - 1e-12 * (1.0 + std::abs(t_start))) return false;
  const Eigen::Vector2d q = o + t * d - c;
  if (q.x() * c.x() < 0.0 || q.y() * c.y() < 0.0) return false;  // left the cell: missed the arc
  hit.t = t;
  hit.normal = q / r;
  return true;
}

}  // namespace

BilletMassProperties billetMassProperties(const BilletGeometry& g) {
  const double h = 0.5 * g.width_m;
  const double r = g.corner_radius_m;
  const double a = h - r;
  BilletMassProperties m;
  m.section_area_m2 = 4.0 * a * (h + r) + kPi * r * r;
  // Second moment of the rounded section about a centroidal axis (the same for every in-plane
  // axis of a square): the cross of two rectangles plus four quarter discs.
  const double i_section = 4.0 / 3.0 * h * a * a * a + 4.0 * a / 3.0 * (h * h * h - a * a * a) +
                           kPi * a * a * r * r + 8.0 / 3.0 * a * r * r * r + kPi * r * r * r * r / 4.0;
  m.mass_kg = g.density_kg_m3 * m.section_area_m2 * g.length_m;
  const double rho_len = g.density_kg_m3 * g.length_m;
  const double transverse = rho_len * i_section + m.mass_kg * g.length_m * g.length_m / 12.0;
  m.inertia_kg_m2 = Eigen::Vector3d(transverse, rho_len * 2.0 * i_section, transverse);
  // The bow's parabola averages 2/3 of its sag; the twist turns sections about the axis.
  m.centroid_in_b = centreAxisOffset(g) + Eigen::Vector3d(2.0 / 3.0 * g.bow_m, -0.5 * g.length_m, 0.0);
  return m;
}

SectionMap sectionMap(const BilletGeometry& g, double along_m) {
  SectionMap s;
  s.centre = centreAxisOffset(g);
  const double angle = g.twist_rad_per_m * along_m;
  if (angle != 0.0) s.rotation = Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitY()).toRotationMatrix();
  const double t = g.length_m > 0.0 ? 2.0 * along_m / g.length_m - 1.0 : 0.0;
  s.offset = Eigen::Vector3d(g.bow_m * (1.0 - t * t), 0.0, 0.0);
  return s;
}

double sectionSignedDistance(const BilletGeometry& g, const Eigen::Vector3d& p, Eigen::Vector3d* normal) {
  const double h = 0.5 * g.width_m;
  const double r = g.corner_radius_m;
  const Eigen::Vector2d s = toSquare(g, p);
  const Eigen::Vector2d q(std::abs(s.x()) - (h - r), std::abs(s.y()) - (h - r));
  const Eigen::Vector2d outside = q.cwiseMax(0.0);
  const double d = outside.norm() + std::min(std::max(q.x(), q.y()), 0.0) - r;
  if (normal != nullptr) {
    Eigen::Vector2d n;
    if (q.x() > 0.0 && q.y() > 0.0)
      n = Eigen::Vector2d(sign(s.x()) * q.x(), sign(s.y()) * q.y()).normalized();
    else if (q.x() >= q.y())
      n = Eigen::Vector2d(sign(s.x()), 0.0);
    else
      n = Eigen::Vector2d(0.0, sign(s.y()));
    *normal = fromSquareDirection(n);
  }
  return d;
}

std::optional<BilletRayHit> raycastBillet(const BilletGeometry& g, const Eigen::Vector3d& origin_b,
                                          const Eigen::Vector3d& direction_b) {
  const double h = 0.5 * g.width_m;
  const double r = g.corner_radius_m;
  // The section map depends on the distance behind the head, which depends on the hit: iterate
  // from the origin's section (the tool axis is nearly square to the billet: one or two rounds).
  double along = -origin_b.y();
  for (int iteration = 0; iteration < 6; ++iteration) {
    const SectionMap map = sectionMap(g, along);
    const Eigen::Vector3d o = map.toStraight(origin_b);
    const Eigen::Vector3d d = map.rotation.transpose() * direction_b;
    const Eigen::Vector2d o2 = toSquare(g, o);
    const Eigen::Vector2d d2((d.x() + d.z()) / kSqrt2, (d.z() - d.x()) / kSqrt2);
    SquareHit sq;
    if (!castRoundedSquare(h, r, o2, d2, sq)) return std::nullopt;
    const Eigen::Vector3d p = o + sq.t * d;
    const double hit_along = -p.y();
    const bool converged = std::abs(hit_along - along) < 1e-9 || (g.bow_m == 0.0 && g.twist_rad_per_m == 0.0);
    along = hit_along;
    if (!converged && iteration < 5) continue;
    if (hit_along < 0.0 || hit_along > g.length_m) return std::nullopt;
    BilletRayHit hit;
    hit.t = sq.t;
    hit.along_m = hit_along;
    hit.origin_inside = sq.origin_inside;
    const SectionMap final_map = sectionMap(g, hit_along);
    hit.point_b = final_map.toDeformed(p);
    hit.normal_b = sq.origin_inside ? Eigen::Vector3d::Zero()
                                    : Eigen::Vector3d(final_map.rotation * fromSquareDirection(sq.normal));
    return hit;
  }
  return std::nullopt;
}

}  // namespace billetmark::sim
