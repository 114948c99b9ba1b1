#include "texture_field.hpp"

#include <algorithm>
#include <cmath>

#include "rng.hpp"

namespace billetmark::render::detail {
namespace {

double u01(std::uint32_t h) { return static_cast<double>(h >> 8) * (1.0 / 16777216.0); }

}  // namespace

double valueNoise(double x, double y, std::uint32_t seed) {
  const double ix = std::floor(x);
  const double iy = std::floor(y);
  double fx = x - ix;
  double fy = y - iy;
  fx = fx * fx * (3.0 - 2.0 * fx);
  fy = fy * fy * (3.0 - 2.0 * fy);
  const std::uint32_t bx = static_cast<std::uint32_t>(static_cast<std::int64_t>(ix)) * 0x8da6b343u;
  const std::uint32_t by = static_cast<std::uint32_t>(static_cast<std::int64_t>(iy)) * 0xd8163841u;
  const std::uint32_t bx1 = bx + 0x8da6b343u;
  const std::uint32_t by1 = by + 0xd8163841u;
  const double a = u01(hash32(bx ^ by ^ seed));
  const double b = u01(hash32(bx1 ^ by ^ seed));
  const double c = u01(hash32(bx ^ by1 ^ seed));
  const double d = u01(hash32(bx1 ^ by1 ^ seed));
  const double top = a + (b - a) * fx;
  const double bottom = c + (d - c) * fx;
  return top + (bottom - top) * fy;
}

float groundField(std::uint32_t seed, const Eigen::Vector2d& s) {
  const Eigen::Vector2d q = s / kGroundCellM;
  return static_cast<float>(
      valueNoise(0.6 * q.x() - 0.8 * q.y() + 3.7, 0.8 * q.x() + 0.6 * q.y() + 11.9, seed ^ 0xb5297a4du));
}

float floorField(const Eigen::Vector2d& xy) {
  const Eigen::Vector2d q = xy * 6.0;
  return static_cast<float>(0.6 + 0.8 * valueNoise(0.8 * q.x() - 0.6 * q.y(), 0.6 * q.x() + 0.8 * q.y(), 0x51ed270du));
}

double grainContrastFactor(double w) {
  if (!(w > 0.0)) return 1.0;
  const double box = 1.0 / std::sqrt(1.0 + 0.55 * w * w);
  return box * std::clamp(3.0 - w, 0.0, 1.0);
}

}  // namespace billetmark::render::detail
