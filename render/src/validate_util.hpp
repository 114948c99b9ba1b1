#pragma once
// Collects "; "-separated problems, each naming its field.

#include <cmath>
#include <sstream>
#include <string>

#include <Eigen/Geometry>

namespace billetmark::render::detail {

class Problems {
 public:
  explicit Problems(std::string prefix = "") : prefix_(std::move(prefix)) {}
  void require(bool ok, const std::string& what) {
    if (ok) return;
    if (any_) out_ << "; ";
    out_ << prefix_ << what;
    any_ = true;
  }
  void positive(double x, const std::string& name) {
    require(std::isfinite(x) && x > 0.0, name + " must be finite and > 0");
  }
  void nonNegative(double x, const std::string& name) {
    require(std::isfinite(x) && x >= 0.0, name + " must be finite and >= 0");
  }
  void finite(double x, const std::string& name) {
    require(std::isfinite(x), name + " must be finite");
  }
  void fraction(double x, const std::string& name) {
    require(std::isfinite(x) && x >= 0.0 && x <= 1.0, name + " must be in [0, 1]");
  }
  void range(double lo, double hi, const std::string& lo_name, const std::string& hi_name) {
    require(std::isfinite(lo) && std::isfinite(hi) && lo <= hi,
            lo_name + " must be finite and <= " + hi_name);
  }
  void pose(const Eigen::Isometry3d& T, const std::string& name) {
    const Eigen::Matrix3d R = T.linear();
    const bool finite_all = R.allFinite() && T.translation().allFinite();
    const bool rigid = finite_all &&
                       (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() <
                           1e-6 &&
                       std::abs(R.determinant() - 1.0) < 1e-6;
    require(rigid, name + " must be a finite rigid transform (rotation orthonormal, det +1)");
  }
  /// Appends another struct's problems, each item prefixed (e.g. "billets[0].mt.").
  void appendPrefixed(const std::string& prefix, const std::string& other) {
    std::size_t start = 0;
    while (start < other.size()) {
      std::size_t end = other.find("; ", start);
      if (end == std::string::npos) end = other.size();
      append(prefix_ + prefix + other.substr(start, end - start));
      start = end + 2;
    }
  }
  void append(const std::string& other) {
    if (other.empty()) return;
    if (any_) out_ << "; ";
    out_ << other;
    any_ = true;
  }
  std::string str() const { return out_.str(); }

 private:
  std::string prefix_;
  std::ostringstream out_;
  bool any_ = false;
};

}  // namespace billetmark::render::detail
