#pragma once
// Small helpers for the --json output: vectors and matrices in millimetres, rounded so that the
// output is stable and readable.

#include <Eigen/Core>
#include <cmath>
#include <nlohmann/json.hpp>

namespace billetmark::app {

using Json = nlohmann::ordered_json;

/// v to a multiple of quantum. A decimal quantum (0.1, 1e-3, ...) divides by its inverse, an
/// integer, so that the result is the double nearest the decimal and prints as it (102.3, not
/// 102.30000000000001).
inline double rounded(double v, double quantum = 1e-6) {
  const double inv = std::round(1.0 / quantum);
  if (quantum < 1.0 && std::abs(inv * quantum - 1.0) < 1e-12) return std::round(v * inv) / inv;
  return std::round(v / quantum) * quantum;
}

inline Json vec(const Eigen::Vector3d& v, double scale = 1.0, double quantum = 1e-6) {
  return Json::array({rounded(v.x() * scale, quantum), rounded(v.y() * scale, quantum),
                      rounded(v.z() * scale, quantum)});
}

inline Json mat(const Eigen::Matrix3d& m, double quantum = 1e-9) {
  Json rows = Json::array();
  for (int i = 0; i < 3; ++i) rows.push_back(vec(m.row(i).transpose(), 1.0, quantum));
  return rows;
}

}  // namespace billetmark::app
