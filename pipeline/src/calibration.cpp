#include "pipeline/calibration.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <sstream>
#include <utility>

#include <Eigen/LU>   // determinant()
#include <Eigen/SVD>

namespace billetmark::pipeline {

namespace {

std::string formatNumber(double v) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.6g", v);
  return buf;
}

// "id 3" or "ids 1, 2, 3": messages name pairs by the id the operator wrote down, not by index.
std::string formatIds(const std::vector<PointPair>& pairs, const std::vector<std::size_t>& idx) {
  std::string s = idx.size() == 1 ? "id " : "ids ";
  for (std::size_t i = 0; i < idx.size(); ++i) {
    if (i > 0) s += ", ";
    s += std::to_string(pairs[idx[i]].id);
  }
  return s;
}

RigidFit failure(CalibrationStatus status, std::string message) {
  RigidFit fit;
  fit.status = status;
  fit.message = std::move(message);
  return fit;
}

// Centred coordinates of one side of the subset (Eq. 8), as columns.
Eigen::Matrix3Xd centred(const Eigen::Matrix3Xd& pts, Eigen::Vector3d* centroid) {
  *centroid = pts.rowwise().mean();
  return pts.colwise() - *centroid;
}

// Rotation is undetermined when a set has rank < 2 after centring; reported, not guessed.
std::string degeneracy(const Eigen::Matrix3Xd& centred_pts, const CalibrationConfig& config) {
  const double spread = centred_pts.colwise().norm().maxCoeff();
  if (!(spread >= config.min_spread_m)) {
    return "are coincident (all within " + formatNumber(spread) + " m of their centroid, "
           "min_spread_m = " + formatNumber(config.min_spread_m) + ")";
  }
  // Singular values of the centred 3xN matrix directly (not sqrt of scatter eigenvalues) so the
  // ratio is resolved well below sqrt(machine epsilon).
  const Eigen::JacobiSVD<Eigen::Matrix3Xd> svd(centred_pts);
  const Eigen::Vector3d s = svd.singularValues();
  const double ratio = s(1) / s(0);
  if (!(ratio >= config.collinear_ratio)) {
    return "are collinear (second/first singular value " + formatNumber(ratio) +
           " < collinear_ratio " + formatNumber(config.collinear_ratio) + ")";
  }
  return {};
}

// Algorithm 3 on pairs[idx]; residuals follow idx. Config is assumed validated.
RigidFit fitSubset(const std::vector<PointPair>& pairs, const std::vector<std::size_t>& idx,
                   const CalibrationConfig& config) {
  const std::size_t n = idx.size();
  if (n < 3) {
    return failure(CalibrationStatus::kTooFewPairs,
                   "need at least 3 pairs, got " + std::to_string(n) +
                       (n > 0 ? " (" + formatIds(pairs, idx) + ")" : std::string()));
  }

  std::vector<std::size_t> bad;
  for (std::size_t i : idx) {
    if (!pairs[i].p_manip_m.allFinite() || !pairs[i].q_cam_m.allFinite()) bad.push_back(i);
  }
  if (!bad.empty()) {
    return failure(CalibrationStatus::kNonFinite,
                   "non-finite coordinate in pair " + formatIds(pairs, bad));
  }

  Eigen::Matrix3Xd P(3, static_cast<Eigen::Index>(n));
  Eigen::Matrix3Xd Q(3, static_cast<Eigen::Index>(n));
  for (std::size_t c = 0; c < n; ++c) {
    P.col(static_cast<Eigen::Index>(c)) = pairs[idx[c]].p_manip_m;
    Q.col(static_cast<Eigen::Index>(c)) = pairs[idx[c]].q_cam_m;
  }

  // Eq. (8): centroids p̄, q̄ and eccentric coordinates.
  Eigen::Vector3d p_bar;
  Eigen::Vector3d q_bar;
  const Eigen::Matrix3Xd Pc = centred(P, &p_bar);
  const Eigen::Matrix3Xd Qc = centred(Q, &q_bar);

  const std::string deg_p = degeneracy(Pc, config);
  if (!deg_p.empty()) {
    return failure(CalibrationStatus::kCollinear,
                   "manipulator points of pair " + formatIds(pairs, idx) + " " + deg_p);
  }
  const std::string deg_q = degeneracy(Qc, config);
  if (!deg_q.empty()) {
    return failure(CalibrationStatus::kCollinear,
                   "3D camera points of pair " + formatIds(pairs, idx) + " " + deg_q);
  }

  // Eq. (9): argmin sum |q_i - R q'_i|^2 is R = U diag(1, 1, d) V^T with W = sum q_i q'_i^T =
  // U S V^T. d = det(U V^T) flips the weakest axis when the unconstrained optimum is a
  // reflection (mirrored or planar sets), so det(R) = +1 always.
  const Eigen::Matrix3d W = Pc * Qc.transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(W, Eigen::ComputeFullU | Eigen::ComputeFullV);
  const Eigen::Matrix3d& U = svd.matrixU();
  const Eigen::Matrix3d& V = svd.matrixV();
  Eigen::Vector3d d(1.0, 1.0, (U * V.transpose()).determinant() < 0.0 ? -1.0 : 1.0);

  RigidFit fit;
  fit.T_manip_cam3d.R = U * d.asDiagonal() * V.transpose();
  // Eq. (10): t = p̄ - R q̄.
  fit.T_manip_cam3d.t = p_bar - fit.T_manip_cam3d.R * q_bar;

  if (!fit.T_manip_cam3d.R.allFinite() || !fit.T_manip_cam3d.t.allFinite()) {
    // Only reachable when finite inputs overflow (|coordinates| near DBL_MAX).
    return failure(CalibrationStatus::kNonFinite,
                   "fit of pair " + formatIds(pairs, idx) + " overflowed to non-finite values");
  }

  fit.residuals_m.reserve(n);
  double sum_sq = 0.0;
  for (std::size_t c = 0; c < n; ++c) {
    const auto col = static_cast<Eigen::Index>(c);
    const double r = (P.col(col) - fit.T_manip_cam3d.apply(Q.col(col))).norm();
    fit.residuals_m.push_back(r);
    sum_sq += r * r;
  }
  fit.rms_m = std::sqrt(sum_sq / static_cast<double>(n));
  return fit;
}

}  // namespace

Eigen::Vector3d RigidTransform::apply(const Eigen::Vector3d& p) const { return R * p + t; }

RigidTransform RigidTransform::inverse() const {
  // q = R^T (p - t), valid because R is a rotation.
  RigidTransform inv;
  inv.R = R.transpose();
  inv.t = -(inv.R * t);
  return inv;
}

RigidTransform RigidTransform::operator*(const RigidTransform& rhs) const {
  RigidTransform out;
  out.R = R * rhs.R;
  out.t = R * rhs.t + t;
  return out;
}

double rotationAngleBetween(const Eigen::Matrix3d& Ra, const Eigen::Matrix3d& Rb) {
  // acos((tr - 1) / 2) loses half the digits near 0; atan2(sin, cos) does not.
  const Eigen::Matrix3d M = Ra.transpose() * Rb;
  const double c = 0.5 * (M.trace() - 1.0);
  const Eigen::Vector3d axis(M(2, 1) - M(1, 2), M(0, 2) - M(2, 0), M(1, 0) - M(0, 1));
  const double s = 0.5 * axis.norm();
  return std::atan2(s, c);
}

std::string CalibrationConfig::validate() const {
  // Written as !(x op y) so NaN fails every check.
  if (!(std::isfinite(collinear_ratio) && collinear_ratio > 0.0 && collinear_ratio < 1.0)) {
    return "collinear_ratio must be in (0, 1), got " + formatNumber(collinear_ratio);
  }
  if (!(std::isfinite(min_spread_m) && min_spread_m > 0.0)) {
    return "min_spread_m must be finite and > 0, got " + formatNumber(min_spread_m);
  }
  if (!(std::isfinite(outlier_min_residual_m) && outlier_min_residual_m >= 0.0)) {
    return "outlier_min_residual_m must be finite and >= 0, got " +
           formatNumber(outlier_min_residual_m);
  }
  if (!(std::isfinite(outlier_factor) && outlier_factor > 0.0)) {
    return "outlier_factor must be finite and > 0, got " + formatNumber(outlier_factor);
  }
  if (min_pairs_for_outlier_check < 4) {
    return "min_pairs_for_outlier_check must be >= 4 (leave-one-out needs >= 3 pairs left), "
           "got " + std::to_string(min_pairs_for_outlier_check);
  }
  return {};
}

const char* toString(CalibrationStatus status) {
  switch (status) {
    case CalibrationStatus::kOk: return "ok";
    case CalibrationStatus::kTooFewPairs: return "too few pairs";
    case CalibrationStatus::kNonFinite: return "non-finite coordinate";
    case CalibrationStatus::kCollinear: return "collinear or coincident points";
    case CalibrationStatus::kInvalidConfig: return "invalid config";
  }
  return "unknown";
}

bool RigidFit::ok() const { return status == CalibrationStatus::kOk; }

RigidFit fitRigidTransform(const std::vector<PointPair>& pairs, const CalibrationConfig& config) {
  const std::string invalid = config.validate();
  if (!invalid.empty()) return failure(CalibrationStatus::kInvalidConfig, invalid);
  std::vector<std::size_t> idx(pairs.size());
  std::iota(idx.begin(), idx.end(), std::size_t{0});
  return fitSubset(pairs, idx, config);
}

CalibrationResult calibrate(const std::vector<PointPair>& pairs, const CalibrationConfig& config,
                            bool drop_outliers) {
  CalibrationResult result;
  result.all_pairs = fitRigidTransform(pairs, config);
  if (!result.all_pairs.ok()) return result;

  std::vector<std::size_t> active(pairs.size());
  std::iota(active.begin(), active.end(), std::size_t{0});

  const auto min_pairs = static_cast<std::size_t>(config.min_pairs_for_outlier_check);
  bool first_round = true;
  while (active.size() >= min_pairs) {
    std::optional<FlaggedPair> worst;
    std::size_t worst_pos = 0;
    std::vector<std::size_t> others;
    others.reserve(active.size() - 1);
    for (std::size_t j = 0; j < active.size(); ++j) {
      others.clear();
      for (std::size_t k = 0; k < active.size(); ++k) {
        if (k != j) others.push_back(active[k]);
      }
      const RigidFit loo = fitSubset(pairs, others, config);
      // A pair whose removal leaves a degenerate set is structurally needed; it cannot be judged.
      if (!loo.ok()) continue;
      const PointPair& pp = pairs[active[j]];
      const FlaggedPair entry{active[j], pp.id,
                              (pp.p_manip_m - loo.T_manip_cam3d.apply(pp.q_cam_m)).norm(),
                              loo.rms_m};
      if (first_round) result.loo_all_pairs.push_back(entry);
      // "Worst" = the pair whose removal leaves the best fit. Ranking by raw LOO residual instead
      // picks a good pair about 5% of the time at 6 pairs (about half at 4): a bad pair left in
      // a small fit drags it so far that a good pair left out misses it by more.
      if (!worst || entry.loo_rms_m < worst->loo_rms_m) {
        worst = entry;
        worst_pos = j;
      }
    }
    first_round = false;
    if (!worst) break;
    // Flag only a pair that misses by far more than the others scatter, and by a physically
    // meaningful distance: a 4-pair fit can have a tiny RMS.
    const double threshold =
        std::max(config.outlier_min_residual_m, config.outlier_factor * worst->loo_rms_m);
    if (!(worst->loo_residual_m > threshold)) break;
    result.outliers.push_back(*worst);
    active.erase(active.begin() + static_cast<std::ptrdiff_t>(worst_pos));
  }

  if (drop_outliers) {
    result.without_outliers = fitSubset(pairs, active, config);
    for (std::size_t i : active) result.used_ids.push_back(pairs[i].id);
  } else {
    for (const PointPair& pp : pairs) result.used_ids.push_back(pp.id);
  }
  return result;
}

Eigen::Vector3d ontoChalkPlane(const RigidTransform& T_manip_cam3d, const Eigen::Vector3d& p_m, double* along_m) {
  const Eigen::Vector3d u = T_manip_cam3d.R.col(1).normalized();
  const double a = (p_m - T_manip_cam3d.t).dot(u);
  if (along_m) *along_m = a;
  return p_m - a * u;
}

StaticLineFit fitStaticLine(const std::vector<double>& x_m, const std::vector<Eigen::Vector3d>& p_m,
                            double min_span_m) {
  StaticLineFit out;
  if (x_m.size() != p_m.size()) {
    out.message = std::to_string(x_m.size()) + " x_2d values for " + std::to_string(p_m.size()) + " points";
    return out;
  }
  if (x_m.size() < 2) {
    out.message = std::to_string(x_m.size()) + " pair(s): at least 2 are needed";
    return out;
  }
  for (std::size_t i = 0; i < x_m.size(); ++i) {
    if (!std::isfinite(x_m[i]) || !p_m[i].allFinite()) {
      out.message = "pair " + std::to_string(i + 1) + " is not finite";
      return out;
    }
  }
  const auto [lo, hi] = std::minmax_element(x_m.begin(), x_m.end());
  out.x_span_m = *hi - *lo;
  if (!(out.x_span_m >= min_span_m)) {
    std::ostringstream why;
    why << "the pairs' x_2d span " << out.x_span_m * 1e3 << " mm (at least " << min_span_m * 1e3
        << " mm is needed: spread the points across the face)";
    out.message = why.str();
    return out;
  }
  const double n = static_cast<double>(x_m.size());
  double mx = 0;
  Eigen::Vector3d mp = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < x_m.size(); ++i) {
    mx += x_m[i];
    mp += p_m[i];
  }
  mx /= n;
  mp /= n;
  double sxx = 0;
  Eigen::Vector3d sxp = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < x_m.size(); ++i) {
    sxx += (x_m[i] - mx) * (x_m[i] - mx);
    sxp += (x_m[i] - mx) * (p_m[i] - mp);
  }
  out.direction = sxp / sxx;
  out.origin_m = mp - mx * out.direction;
  double ss = 0;
  for (std::size_t i = 0; i < x_m.size(); ++i) {
    const double r = (p_m[i] - (out.origin_m + x_m[i] * out.direction)).norm();
    out.residuals_m.push_back(r);
    ss += r * r;
  }
  out.rms_m = std::sqrt(ss / n);
  return out;
}

}  // namespace billetmark::pipeline
