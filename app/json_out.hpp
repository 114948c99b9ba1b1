#pragma once
// Small helpers for the --json output: vectors and matrices in millimetres, rounded so that the
// output is stable and readable.

#include <Eigen/Core>
#include <cmath>
#include <nlohmann/json.hpp>

namespace billetmark::app {

using Json = nlohmann::ordered_json;

inline double rounded(double v, double quantum = 1e-6) { return std::round(v / quantum) * quantum; }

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
