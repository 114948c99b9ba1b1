#include "render/billet_surface.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>

namespace billetmark::render {
namespace {

constexpr double kPi = 3.14159265358979323846;
const double kInvSqrt2 = 1.0 / std::sqrt(2.0);

/// Side k of the sharp square cross-section (x, z of B): start corner, unit tangent, outward
/// unit normal. See the top of billet_surface.hpp for the order.
struct Side {
  Eigen::Vector2d start;
  Eigen::Vector2d tangent;
  Eigen::Vector2d normal;
};

std::array<Side, 4> sides(double L) {
  const double h = L * kInvSqrt2;
  const double s = kInvSqrt2;
  return {{
      {{-h, -h}, {s, s}, {-s, s}},        // face B: -X corner -> ridge
      {{0.0, 0.0}, {s, -s}, {s, s}},      // face A: ridge -> +X corner
      {{h, -h}, {-s, -s}, {s, -s}},       // lower +X: +X corner -> bottom
      {{0.0, -2.0 * h}, {-s, s}, {-s, -s}}  // lower -X: bottom -> -X corner
  }};
}

double wrap(double p, double period) {
  double q = std::fmod(p, period);
  if (q < 0.0) q += period;
  return q;
}

/// Cross-section point and normal at perimeter q in [0, 4L).
void sectionPoint(double L, double r, double q, Eigen::Vector2d& point, Eigen::Vector2d& normal) {
  const auto sd = sides(L);
  int k = static_cast<int>(std::floor(q / L));
  k = std::clamp(k, 0, 3);
  const double s = q - k * L;
  if (r > 0.0 && (s < r || s > L - r)) {
    // Corner j between side j-1 and side j; local arc coordinate t in [-r, r].
    const int j = s < r ? k : (k + 1) % 4;
    const double t = s < r ? s : s - L;
    const Side& before = sd[static_cast<std::size_t>((j + 3) % 4)];
    const Side& after = sd[static_cast<std::size_t>(j)];
    const double phi = (t + r) / (2.0 * r) * (kPi / 2.0);
    normal = std::cos(phi) * before.normal + std::sin(phi) * after.normal;
    const Eigen::Vector2d centre = after.start - r * before.normal - r * after.normal;
    point = centre + r * normal;
    return;
  }
  const Side& side = sd[static_cast<std::size_t>(k)];
  point = side.start + s * side.tangent;
  normal = side.normal;
}

}  // namespace

double perimeterLength(const sim::BilletGeometry& g) { return 4.0 * g.width_m; }

double perimeterOf(const sim::BilletGeometry& g, sim::BilletFace face, double across_m) {
  return face == sim::BilletFace::kB ? across_m : g.width_m + across_m;
}

SurfaceRegion regionAt(const sim::BilletGeometry& g, double perimeter_m) {
  const double L = g.width_m;
  const double r = g.corner_radius_m;
  const double q = wrap(perimeter_m, 4.0 * L);
  const int k = std::clamp(static_cast<int>(std::floor(q / L)), 0, 3);
  const double s = q - k * L;
  static constexpr SurfaceRegion kCornerAtStart[4] = {
      SurfaceRegion::kCornerMinusX, SurfaceRegion::kCornerRidge, SurfaceRegion::kCornerPlusX,
      SurfaceRegion::kCornerBottom};
  if (r > 0.0 && s < r) return kCornerAtStart[k];
  if (r > 0.0 && s > L - r) return kCornerAtStart[(k + 1) % 4];
  return static_cast<SurfaceRegion>(k);
}

Eigen::Vector3d straightSurfacePoint(const sim::BilletGeometry& g, double perimeter_m,
                                     double along_m, Eigen::Vector3d* normal) {
  Eigen::Vector2d p2;
  Eigen::Vector2d n2;
  sectionPoint(g.width_m, g.corner_radius_m, wrap(perimeter_m, 4.0 * g.width_m), p2, n2);
  if (normal != nullptr) *normal = Eigen::Vector3d(n2.x(), 0.0, n2.y());
  return {p2.x(), -along_m, p2.y()};
}

Eigen::Vector3d surfacePoint(const sim::BilletGeometry& g, double perimeter_m, double along_m,
                             Eigen::Vector3d* normal) {
  Eigen::Vector3d n;
  const Eigen::Vector3d p = straightSurfacePoint(g, perimeter_m, along_m, &n);
  if (normal != nullptr) {
    const double a = g.twist_rad_per_m * along_m;
    // The twist turns the section about +Y_B: x' = c x + s z, z' = -s x + c z.
    *normal = Eigen::Vector3d(std::cos(a) * n.x() + std::sin(a) * n.z(), 0.0,
                              -std::sin(a) * n.x() + std::cos(a) * n.z());
  }
  return sim::deformBilletPoint(g, p);
}

Eigen::Vector2d surfaceCoordOf(const sim::BilletGeometry& g, const Eigen::Vector3d& p_billet) {
  const double L = g.width_m;
  const double r = g.corner_radius_m;
  const double along = -p_billet.y();
  // Undo the bow, then the twist.
  double x = p_billet.x();
  double z = p_billet.z();
  if (g.bow_m != 0.0 && g.length_m > 0.0) {
    const double t = 2.0 * along / g.length_m - 1.0;
    x -= g.bow_m * (1.0 - t * t);
  }
  if (g.twist_rad_per_m != 0.0) {
    const Eigen::Vector3d c = sim::centreAxisOffset(g);
    const double a = -g.twist_rad_per_m * along;
    const double dx = x - c.x();
    const double dz = z - c.z();
    x = c.x() + std::cos(a) * dx + std::sin(a) * dz;
    z = c.z() - std::sin(a) * dx + std::cos(a) * dz;
  }
  const Eigen::Vector2d P(x, z);
  const auto sd = sides(L);
  double best = std::numeric_limits<double>::infinity();
  double best_p = 0.0;
  for (int k = 0; k < 4; ++k) {
    const Side& side = sd[static_cast<std::size_t>(k)];
    const double s = std::clamp((P - side.start).dot(side.tangent), r, L - r);
    const double d = (P - (side.start + s * side.tangent)).norm();
    if (d < best) {
      best = d;
      best_p = k * L + s;
    }
  }
  if (r > 0.0) {
    for (int j = 0; j < 4; ++j) {
      const Side& before = sd[static_cast<std::size_t>((j + 3) % 4)];
      const Side& after = sd[static_cast<std::size_t>(j)];
      const Eigen::Vector2d centre = after.start - r * before.normal - r * after.normal;
      const Eigen::Vector2d d = P - centre;
      const double len = d.norm();
      if (len <= 0.0) continue;
      const double phi = std::atan2(d.dot(after.normal), d.dot(before.normal));
      if (phi < 0.0 || phi > kPi / 2.0) continue;
      const double dist = std::abs(len - r);
      if (dist < best) {
        best = dist;
        best_p = j * L - r + 2.0 * r * (phi / (kPi / 2.0));
      }
    }
  }
  return {wrap(best_p + L, 4.0 * L) - L, along};
}

}  // namespace billetmark::render
