// Rigid calibration between the 3D camera and the manipulator (paper Section 5.2, Algorithm 3,
// Eqs. 7-10) plus the leave-one-out outlier check the paper's procedure lacks: the printed
// Table 3 has one pair (k = 6) that does not fit, and a tool must catch that by itself.
//
// Everything is SI (metres, radians) in double precision. Nothing here throws on bad input:
// degenerate data is reported through CalibrationStatus and a message.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "pipeline/geometry.hpp"

namespace billetmark::pipeline {

/// A proper rigid motion: p_target = R * p_source + t (Eq. 7). R is assumed orthonormal with
/// det = +1; inverse() relies on that (R^-1 = R^T).
struct RigidTransform {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();  ///< metres

  Eigen::Vector3d apply(const Eigen::Vector3d& p) const;
  RigidTransform inverse() const;
  /// (A * B).apply(p) == A.apply(B.apply(p)).
  RigidTransform operator*(const RigidTransform& rhs) const;
};

/// Geodesic angle (radians, in [0, pi]) of the relative rotation Ra^T Rb. Computed with atan2 so
/// it stays accurate for tiny angles; for near-rotations (e.g. a matrix printed to four decimals)
/// it returns the angle of their antisymmetric/trace parts, which is close to the geodesic.
double rotationAngleBetween(const Eigen::Matrix3d& Ra, const Eigen::Matrix3d& Rb);

/// One correspondence: the same physical point in the manipulator frame (p, target) and in the
/// 3D camera frame (q, source).
struct PointPair {
  int id = 0;  ///< the "k" column of Table 3; used in messages and reports
  Eigen::Vector3d p_manip_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d q_cam_m = Eigen::Vector3d::Zero();
};

struct CalibrationConfig {
  /// Second/first singular value of the centred set below which the set is collinear.
  double collinear_ratio = 1e-6;
  /// All points within this of the centroid: coincident.
  double min_spread_m = 1e-6;
  /// A pair is never an outlier below this leave-one-out residual.
  double outlier_min_residual_m = 0.030;
  /// ... nor below outlier_factor x RMS of the fit without it.
  double outlier_factor = 4.0;
  /// Leave-one-out needs >= 3 pairs left, so at least 4.
  int min_pairs_for_outlier_check = 4;

  /// Empty when valid, else what is wrong.
  std::string validate() const;
};

enum class CalibrationStatus {
  kOk,
  kTooFewPairs,   ///< fewer than 3 pairs
  kNonFinite,     ///< a NaN/inf coordinate (or the fit overflowed)
  kCollinear,     ///< collinear or coincident points in either set: rotation not determined
  kInvalidConfig  ///< CalibrationConfig::validate() failed
};

const char* toString(CalibrationStatus status);

struct RigidFit {
  CalibrationStatus status = CalibrationStatus::kOk;
  std::string message;  ///< why, when status != kOk (names the pair ids involved)
  RigidTransform T_manip_cam3d;  ///< p_manip = R * q_cam + t
  std::vector<double> residuals_m;  ///< |p - (R q + t)| per pair, input order (empty unless ok)
  double rms_m = 0.0;

  bool ok() const;
};

/// Least-squares rigid fit of p = R q + t (Algorithm 3 with the det(R) = +1 fix).
RigidFit fitRigidTransform(const std::vector<PointPair>& pairs,
                           const CalibrationConfig& config = {});

/// A pair's leave-one-out result: its residual against the fit of the other pairs of that round.
struct FlaggedPair {
  std::size_t index = 0;  ///< index into the input vector
  int id = 0;
  double loo_residual_m = 0.0;  ///< |p - (R q + t)| with R, t fitted without this pair
  double loo_rms_m = 0.0;       ///< RMS of that fit (without this pair)
};

struct CalibrationResult {
  RigidFit all_pairs;  ///< fit on every pair
  /// Pairs that do not fit, in the order flagged (worst first: one per round).
  std::vector<FlaggedPair> outliers;
  /// Refit without the flagged pairs; set whenever drop_outliers is true and all_pairs is ok
  /// (equal to all_pairs when nothing was flagged). Its residuals follow used_ids.
  std::optional<RigidFit> without_outliers;
  /// The ids the final fit used: all ids, or the kept ids when outliers were dropped; empty when
  /// all_pairs failed.
  std::vector<int> used_ids;
  /// Diagnostics: first-round leave-one-out result of every pair on the full set, input order.
  /// Entries whose leave-one-out fit was degenerate are omitted.
  std::vector<FlaggedPair> loo_all_pairs;
};

/// Fit all pairs, then detect outliers by iterative leave-one-out: fit without each remaining
/// pair; the worst pair (the one whose removal leaves the lowest-RMS fit) is flagged when its
/// residual against that fit exceeds max(outlier_min_residual_m, outlier_factor * RMS of that
/// fit); drop it and repeat while at least min_pairs_for_outlier_check pairs remain. Outliers
/// are always reported; drop_outliers only decides whether without_outliers is computed and used.
/// Limitation: two bad pairs of similar size mask each other (each inflates the RMS the other
/// is judged against), so only one gross error among few pairs is reliably caught.
CalibrationResult calibrate(const std::vector<PointPair>& pairs,
                            const CalibrationConfig& config = {}, bool drop_outliers = false);

/// The static 2D-camera -> manipulator calibration of one face, which the paper's initial method
/// uses: p_M(x) = origin + x * direction, where x is the flaw's x_2d (across the face from its
/// reference edge) and p_M the manipulator's contact point, with the billet at its calibrated
/// place. Least squares over (x_2d, p_M) pairs. The face is rigid, so |direction| is about 1.
struct StaticLineFit {
  std::string message;  ///< why it failed; empty when ok
  Eigen::Vector3d origin_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitX();
  std::vector<double> residuals_m;  ///< |p - (origin + x direction)| per pair, input order
  double rms_m = 0.0;
  double x_span_m = 0.0;  ///< max x - min x over the pairs

  bool ok() const { return message.empty(); }
};

/// One point of the static calibration: a mark's x_2d on `face` and the manipulator's contact
/// point where it made the mark.
struct StaticPair {
  int id = 0;
  Face face = Face::kA;
  double x2d_m = 0.0;
  Eigen::Vector3d p_manip_m = Eigen::Vector3d::Zero();
};

/// p (in M) slid along the line's travel onto the chalk's plane. The travel in M is the 3D
/// camera's y_3d axis (R e_y), and the chalk meets a flaw where T_manip_cam3d maps y_3d = 0, so
/// the plane is {p : (p - t) . R e_y = 0}. A static calibration's marks lie along the resting
/// billet wherever the robot could make them; their targets lie on this plane. `along_m`, when
/// given, receives how far p was from it.
Eigen::Vector3d ontoChalkPlane(const RigidTransform& T_manip_cam3d, const Eigen::Vector3d& p_m,
                               double* along_m = nullptr);

/// Fails (with the reason) on fewer than 2 pairs, unequal lengths, a non-finite value, or x_2d
/// values spanning less than min_span_m (the direction is then not determined).
StaticLineFit fitStaticLine(const std::vector<double>& x_m, const std::vector<Eigen::Vector3d>& p_m,
                            double min_span_m = 0.005);

}  // namespace billetmark::pipeline
