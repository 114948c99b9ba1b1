// Tests for the camera -> manipulator rigid calibration (paper Section 5.2 / 6.1, Eqs. 7-10).
#include "pipeline/calibration.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <gtest/gtest.h>

namespace {

using billetmark::pipeline::calibrate;
using billetmark::pipeline::CalibrationConfig;
using billetmark::pipeline::CalibrationResult;
using billetmark::pipeline::CalibrationStatus;
using billetmark::pipeline::fitRigidTransform;
using billetmark::pipeline::PointPair;
using billetmark::pipeline::RigidFit;
using billetmark::pipeline::RigidTransform;
using billetmark::pipeline::rotationAngleBetween;
using billetmark::pipeline::toString;

constexpr double kPi = 3.14159265358979323846;
constexpr double kMm = 1e-3;

// Table 3 of the paper as printed, mm: k, p (manipulator, teaching pendant), p' (3D camera).
constexpr double kTable3Mm[6][7] = {
    {1, 0.440, -699.614, -609.065, 51.866, 8.656, 551.423},
    {2, -7.854, -707.887, -584.550, 38.819, -7.414, 536.600},
    {3, -22.004, -710.480, -565.058, 20.969, 10.040, 523.670},
    {4, -70.521, -681.394, -547.310, -27.320, -22.966, 527.000},
    {5, -99.288, -679.490, -577.388, -45.017, -11.765, 546.945},
    {6, -118.263, -703.891, -568.578, 67.579, 0.378, 566.353},
};

// The R and t the paper reports in Section 6.1 (p = R p' + t), t in mm.
const Eigen::Matrix3d& paperR() {
  static const Eigen::Matrix3d R = (Eigen::Matrix3d() << 0.9407, -0.0332, -0.3376,  //
                                    0.0195, -0.9882, 0.1516,                        //
                                    -0.3387, -0.1492, -0.9290)
                                       .finished();
  return R;
}
const Eigen::Vector3d kPaperTm(134.3108 * kMm, -783.6481 * kMm, -74.1692 * kMm);

std::vector<PointPair> table3(bool flip_pair6_qx) {
  std::vector<PointPair> pairs;
  for (const auto& row : kTable3Mm) {
    PointPair pp;
    pp.id = static_cast<int>(row[0]);
    pp.p_manip_m = Eigen::Vector3d(row[1], row[2], row[3]) * kMm;
    pp.q_cam_m = Eigen::Vector3d(row[4], row[5], row[6]) * kMm;
    if (flip_pair6_qx && pp.id == 6) pp.q_cam_m.x() = -pp.q_cam_m.x();
    pairs.push_back(pp);
  }
  return pairs;
}

// RMS of |p - (R q + t)| for an arbitrary (possibly not orthonormal) R, as the paper applies it.
double rmsUnder(const Eigen::Matrix3d& R, const Eigen::Vector3d& t,
                const std::vector<PointPair>& pairs) {
  double ss = 0.0;
  for (const PointPair& pp : pairs) ss += (pp.p_manip_m - (R * pp.q_cam_m + t)).squaredNorm();
  return std::sqrt(ss / static_cast<double>(pairs.size()));
}

// Best translation for a given R (Eq. 10), so RMS is a function of R alone.
double rmsForRotation(const Eigen::Matrix3d& R, const std::vector<PointPair>& pairs) {
  Eigen::Vector3d p_bar = Eigen::Vector3d::Zero();
  Eigen::Vector3d q_bar = Eigen::Vector3d::Zero();
  for (const PointPair& pp : pairs) {
    p_bar += pp.p_manip_m;
    q_bar += pp.q_cam_m;
  }
  p_bar /= static_cast<double>(pairs.size());
  q_bar /= static_cast<double>(pairs.size());
  return rmsUnder(R, p_bar - R * q_bar, pairs);
}

// The unconstrained Kabsch answer U V^T, without the det fix, to show when the fix matters.
Eigen::Matrix3d naiveSvdRotation(const std::vector<PointPair>& pairs) {
  Eigen::Vector3d p_bar = Eigen::Vector3d::Zero();
  Eigen::Vector3d q_bar = Eigen::Vector3d::Zero();
  for (const PointPair& pp : pairs) {
    p_bar += pp.p_manip_m;
    q_bar += pp.q_cam_m;
  }
  p_bar /= static_cast<double>(pairs.size());
  q_bar /= static_cast<double>(pairs.size());
  Eigen::Matrix3d W = Eigen::Matrix3d::Zero();
  for (const PointPair& pp : pairs) W += (pp.p_manip_m - p_bar) * (pp.q_cam_m - q_bar).transpose();
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(W, Eigen::ComputeFullU | Eigen::ComputeFullV);
  return svd.matrixU() * svd.matrixV().transpose();
}

double orthonormalityError(const Eigen::Matrix3d& R) {
  return (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff();
}

Eigen::Matrix3d randomRotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n01(0.0, 1.0);
  // A normalised Gaussian 4-vector is a uniformly distributed unit quaternion.
  Eigen::Quaterniond q(n01(rng), n01(rng), n01(rng), n01(rng));
  return q.normalized().toRotationMatrix();
}

Eigen::Vector3d uniformVec(std::mt19937_64& rng, double half_width) {
  std::uniform_real_distribution<double> u(-half_width, half_width);
  return Eigen::Vector3d(u(rng), u(rng), u(rng));
}

RigidTransform randomTransform(std::mt19937_64& rng) {
  RigidTransform T;
  T.R = randomRotation(rng);
  T.t = uniformVec(rng, 2.0);
  return T;
}

struct Synthetic {
  RigidTransform truth;  // p = R q + t
  std::vector<PointPair> pairs;
  std::vector<Eigen::Vector3d> noise_p, noise_q;
};

// Camera points in a 0.6 m cube somewhere within 1 m of the origin (billet-sized scene).
Synthetic makeSynthetic(std::mt19937_64& rng, int n, double sigma_m) {
  Synthetic s;
  s.truth = randomTransform(rng);
  const Eigen::Vector3d centre = uniformVec(rng, 1.0);
  std::normal_distribution<double> noise(0.0, sigma_m);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector3d q = centre + uniformVec(rng, 0.3);
    const Eigen::Vector3d np(noise(rng), noise(rng), noise(rng));
    const Eigen::Vector3d nq(noise(rng), noise(rng), noise(rng));
    PointPair pp;
    pp.id = 100 + i;
    pp.p_manip_m = s.truth.apply(q) + np;
    pp.q_cam_m = q + nq;
    s.pairs.push_back(pp);
    s.noise_p.push_back(np);
    s.noise_q.push_back(nq);
  }
  return s;
}

// First-order bound on the rotation error of the least-squares fit given the actual noise.
// With a_i = R (q_i - q̄) and e_i = n_p,i - R n_q,i, the small rotation w of the fit solves
// J w = sum a_i x e_i with J = sum (|a_i|^2 I - a_i a_i^T), so
// |w| <= sqrt(sum |a_i|^2) sqrt(sum |e_i|^2) / lambda_min(J) (Cauchy-Schwarz). Factor 2 covers
// the second-order terms. The translation error is then at most
// |mean n_p| + |mean n_q| + angle * |q̄| (from Eq. 10).
struct NoiseBound {
  double angle_rad;
  double translation_m;
  double rms_true_m;  // RMS under the true transform: the fit must not be worse
  Eigen::Vector3d rotvec_first_order;  // J^-1 sum a_i x e_i: the predicted rotation error
};

NoiseBound noiseBound(const Synthetic& s, const std::vector<std::size_t>& use) {
  const double n = static_cast<double>(use.size());
  Eigen::Vector3d q_bar = Eigen::Vector3d::Zero();
  Eigen::Vector3d mean_np = Eigen::Vector3d::Zero();
  Eigen::Vector3d mean_nq = Eigen::Vector3d::Zero();
  for (std::size_t i : use) {
    q_bar += s.pairs[i].q_cam_m - s.noise_q[i];
    mean_np += s.noise_p[i];
    mean_nq += s.noise_q[i];
  }
  q_bar /= n;
  mean_np /= n;
  mean_nq /= n;
  Eigen::Matrix3d J = Eigen::Matrix3d::Zero();
  Eigen::Vector3d torque = Eigen::Vector3d::Zero();
  double sum_a2 = 0.0;
  double sum_e2 = 0.0;
  double sum_true2 = 0.0;
  for (std::size_t i : use) {
    const Eigen::Vector3d a = s.truth.R * (s.pairs[i].q_cam_m - s.noise_q[i] - q_bar);
    const Eigen::Vector3d e = s.noise_p[i] - s.truth.R * s.noise_q[i];
    J += a.squaredNorm() * Eigen::Matrix3d::Identity() - a * a.transpose();
    torque += a.cross(e);
    sum_a2 += a.squaredNorm();
    sum_e2 += e.squaredNorm();
    const PointPair& pp = s.pairs[i];
    sum_true2 += (pp.p_manip_m - s.truth.apply(pp.q_cam_m)).squaredNorm();
  }
  const double lambda_min = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(J).eigenvalues()(0);
  NoiseBound b;
  b.angle_rad = 2.0 * std::sqrt(sum_a2) * std::sqrt(sum_e2) / lambda_min + 1e-12;
  b.translation_m = mean_np.norm() + mean_nq.norm() + b.angle_rad * q_bar.norm() + 1e-12;
  b.rms_true_m = std::sqrt(sum_true2 / n);
  b.rotvec_first_order = J.ldlt().solve(torque);
  return b;
}

std::vector<std::size_t> allIndices(std::size_t n) {
  std::vector<std::size_t> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = i;
  return v;
}

// The fit is the least-squares minimiser: no nearby rotation (with its best t) does better.
void expectLocallyOptimal(const RigidFit& fit, const std::vector<PointPair>& pairs,
                          std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (int k = 0; k < 200; ++k) {
    const Eigen::Vector3d axis = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized();
    const double angle = 1e-3 * (1 + k % 20);  // 1..20 mrad
    const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, axis).toRotationMatrix() *
                              fit.T_manip_cam3d.R;
    EXPECT_GE(rmsForRotation(R, pairs), fit.rms_m - 1e-12) << "perturbation " << k;
  }
}

// ---------------------------------------------------------------------------------------------
// Table 3 as printed

TEST(Table3Printed, FlagsExactlyPair6) {
  const auto pairs = table3(false);
  const CalibrationResult res = calibrate(pairs, {}, /*drop_outliers=*/true);
  ASSERT_TRUE(res.all_pairs.ok()) << res.all_pairs.message;

  ASSERT_EQ(res.outliers.size(), 1u);
  EXPECT_EQ(res.outliers[0].id, 6);
  EXPECT_EQ(res.outliers[0].index, 5u);
  // Pair 6 misses the five-pair fit by about 140 mm; that fit has about 9.6 mm RMS.
  EXPECT_NEAR(res.outliers[0].loo_residual_m, 0.1402, 0.001);
  EXPECT_NEAR(res.outliers[0].loo_rms_m, 0.00958, 0.0001);

  // Rigid least squares on all six: 49.50 mm RMS. (NOTES.md's "about 45 mm" is the RMS of a
  // similarity fit with scale 0.54, not of a rigid one; a rigid fit cannot get below 49.5 mm.)
  EXPECT_NEAR(res.all_pairs.rms_m, 0.04950, 0.0002);
  EXPECT_GT(res.all_pairs.rms_m, 0.045);

  ASSERT_TRUE(res.without_outliers.has_value());
  ASSERT_TRUE(res.without_outliers->ok()) << res.without_outliers->message;
  EXPECT_NEAR(res.without_outliers->rms_m, 0.00958, 0.0001);
  EXPECT_EQ(res.without_outliers->residuals_m.size(), 5u);
  EXPECT_EQ(res.used_ids, (std::vector<int>{1, 2, 3, 4, 5}));
}

TEST(Table3Printed, OutliersReportedEvenWhenNotDropped) {
  const CalibrationResult res = calibrate(table3(false));
  ASSERT_TRUE(res.all_pairs.ok());
  ASSERT_EQ(res.outliers.size(), 1u);
  EXPECT_EQ(res.outliers[0].id, 6);
  EXPECT_FALSE(res.without_outliers.has_value());
  EXPECT_EQ(res.used_ids, (std::vector<int>{1, 2, 3, 4, 5, 6}));
  ASSERT_EQ(res.loo_all_pairs.size(), 6u);
  for (const auto& f : res.loo_all_pairs) {
    if (f.id != 6) {
      EXPECT_LT(f.loo_residual_m, 0.1) << "id " << f.id;
    }
  }
}

TEST(Table3Printed, AllPairsFitIsLeastSquaresAndBeatsPaper) {
  const auto pairs = table3(false);
  const RigidFit fit = fitRigidTransform(pairs);
  ASSERT_TRUE(fit.ok()) << fit.message;
  ASSERT_EQ(fit.residuals_m.size(), 6u);
  // Residual of pair 6 dominates.
  EXPECT_EQ(std::max_element(fit.residuals_m.begin(), fit.residuals_m.end()) -
                fit.residuals_m.begin(),
            5);
  EXPECT_LE(fit.rms_m, rmsUnder(paperR(), kPaperTm, pairs));
  expectLocallyOptimal(fit, pairs, 11);
}

// ---------------------------------------------------------------------------------------------
// Table 3 with pair 6's q_x sign flipped (-67.579): all six fit

TEST(Table3Corrected, NothingFlaggedAndAtLeastAsGoodAsPaper) {
  const auto pairs = table3(true);
  const CalibrationResult res = calibrate(pairs, {}, /*drop_outliers=*/true);
  ASSERT_TRUE(res.all_pairs.ok()) << res.all_pairs.message;
  EXPECT_TRUE(res.outliers.empty());
  ASSERT_TRUE(res.without_outliers.has_value());
  EXPECT_EQ(res.used_ids, (std::vector<int>{1, 2, 3, 4, 5, 6}));

  const RigidFit& fit = res.all_pairs;
  const double paper_rms = rmsUnder(paperR(), kPaperTm, pairs);
  EXPECT_NEAR(paper_rms, 0.01111, 0.00001);  // the paper's R, t on the corrected pairs
  EXPECT_LE(fit.rms_m, 0.01111);
  EXPECT_LE(fit.rms_m, paper_rms);
  EXPECT_NEAR(fit.rms_m, 0.011053, 0.00001);

  const Eigen::Matrix3d& R = fit.T_manip_cam3d.R;
  const double angle = rotationAngleBetween(R, paperR());
  EXPECT_LT(angle, 4.0 * kPi / 180.0);
  EXPECT_GT(angle, 2.0 * kPi / 180.0);  // about 3.1 deg: the paper's R is not the LS answer
  EXPECT_NEAR(R.determinant(), 1.0, 1e-12);
  EXPECT_LT(orthonormalityError(R), 1e-12);
  // Translation within a few cm of the paper's (about 28 mm off in y).
  EXPECT_LT((fit.T_manip_cam3d.t - kPaperTm).norm(), 0.035);
  expectLocallyOptimal(fit, pairs, 12);
}

TEST(Table3Corrected, PaperRotationIsOnlyApproximatelyOrthonormal) {
  // Four printed decimals: orthonormal to ~1e-4 only, which is why the fit is not compared
  // against it more tightly.
  EXPECT_GT(orthonormalityError(paperR()), 1e-5);
  EXPECT_LT(orthonormalityError(paperR()), 1e-3);
}

// ---------------------------------------------------------------------------------------------
// Property tests over random transforms

class RandomTransform : public ::testing::TestWithParam<int> {
 protected:
  std::uint64_t seed() const { return 0x5eed0000ULL + static_cast<std::uint64_t>(GetParam()); }
  int numPoints() const { return 3 + GetParam() % 48; }  // 3..50
};

TEST_P(RandomTransform, NoiseFreeRecoveredExactly) {
  std::mt19937_64 rng(seed());
  const Synthetic s = makeSynthetic(rng, numPoints(), 0.0);
  const RigidFit fit = fitRigidTransform(s.pairs);
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_LT(rotationAngleBetween(fit.T_manip_cam3d.R, s.truth.R), 1e-9);
  EXPECT_LT((fit.T_manip_cam3d.R - s.truth.R).cwiseAbs().maxCoeff(), 1e-9);
  EXPECT_LT((fit.T_manip_cam3d.t - s.truth.t).norm(), 1e-9);
  EXPECT_LT(fit.rms_m, 1e-9);
  EXPECT_NEAR(fit.T_manip_cam3d.R.determinant(), 1.0, 1e-12);
  EXPECT_LT(orthonormalityError(fit.T_manip_cam3d.R), 1e-12);
  ASSERT_EQ(fit.residuals_m.size(), s.pairs.size());
}

TEST_P(RandomTransform, OneMillimetreNoiseWithinDerivedBound) {
  std::mt19937_64 rng(seed() ^ 0xabcdefULL);
  const Synthetic s = makeSynthetic(rng, numPoints(), 1e-3);
  const RigidFit fit = fitRigidTransform(s.pairs);
  ASSERT_TRUE(fit.ok()) << fit.message;
  const NoiseBound b = noiseBound(s, allIndices(s.pairs.size()));
  ASSERT_LT(b.angle_rad, 0.2) << "bound vacuous for this draw";
  EXPECT_LT(rotationAngleBetween(fit.T_manip_cam3d.R, s.truth.R), b.angle_rad);
  EXPECT_LT((fit.T_manip_cam3d.t - s.truth.t).norm(), b.translation_m);
  // Least squares: never worse than the true transform on the same noisy data.
  EXPECT_LE(fit.rms_m, b.rms_true_m + 1e-12);
  EXPECT_NEAR(fit.T_manip_cam3d.R.determinant(), 1.0, 1e-12);
  // Sharper: the rotation error is the first-order prediction from this noise (the bound above
  // is worst case and uses under 20% of itself on these draws).
  const Eigen::AngleAxisd err(fit.T_manip_cam3d.R * s.truth.R.transpose());
  const Eigen::Vector3d rotvec = err.angle() * err.axis();
  EXPECT_LT((rotvec - b.rotvec_first_order).norm(), 0.25 * b.rotvec_first_order.norm() + 1e-5);
}

TEST_P(RandomTransform, InverseRoundTrips) {
  std::mt19937_64 rng(seed() ^ 0x1234ULL);
  const RigidTransform T = randomTransform(rng);
  for (const RigidTransform& I : {T * T.inverse(), T.inverse() * T}) {
    EXPECT_LT((I.R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT(I.t.norm(), 1e-12);
  }
  for (int k = 0; k < 10; ++k) {
    const Eigen::Vector3d p = uniformVec(rng, 1.5);
    EXPECT_LT((T.inverse().apply(T.apply(p)) - p).norm(), 1e-12);
    EXPECT_LT((T.apply(T.inverse().apply(p)) - p).norm(), 1e-12);
  }
}

TEST_P(RandomTransform, ComposeConsistentWithApply) {
  std::mt19937_64 rng(seed() ^ 0x5678ULL);
  const RigidTransform A = randomTransform(rng);
  const RigidTransform B = randomTransform(rng);
  const RigidTransform AB = A * B;
  for (int k = 0; k < 10; ++k) {
    const Eigen::Vector3d p = uniformVec(rng, 1.5);
    EXPECT_LT((AB.apply(p) - A.apply(B.apply(p))).norm(), 1e-12);
  }
  const RigidTransform lhs = AB.inverse();
  const RigidTransform rhs = B.inverse() * A.inverse();
  EXPECT_LT((lhs.R - rhs.R).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((lhs.t - rhs.t).norm(), 1e-12);
  // Composition of rotations stays a rotation.
  EXPECT_LT(orthonormalityError(AB.R), 1e-12);
}

TEST_P(RandomTransform, RotationAngleBetweenMatchesKnownAngle) {
  std::mt19937_64 rng(seed() ^ 0x9abcULL);
  const Eigen::Matrix3d R0 = randomRotation(rng);
  std::normal_distribution<double> n01(0.0, 1.0);
  const Eigen::Vector3d axis = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized();
  const double angle = 3.0 * (GetParam() + 0.5) / 60.0;  // 0.025 .. 2.98 rad
  const Eigen::Matrix3d R1 = R0 * Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  EXPECT_NEAR(rotationAngleBetween(R0, R1), angle, 1e-12);
  EXPECT_NEAR(rotationAngleBetween(R1, R0), angle, 1e-12);
  // Tiny angles keep their relative precision (acos of the trace would return ~1e-8 or 0).
  const double tiny = 1e-9;
  const Eigen::Matrix3d R2 = R0 * Eigen::AngleAxisd(tiny, axis).toRotationMatrix();
  EXPECT_NEAR(rotationAngleBetween(R0, R2), tiny, 1e-13);
  EXPECT_EQ(rotationAngleBetween(R0, R0), 0.0);
}

INSTANTIATE_TEST_SUITE_P(Seeds, RandomTransform, ::testing::Range(0, 60));

// ---------------------------------------------------------------------------------------------
// Reflection: the unconstrained SVD answer would be a mirror

TEST(Reflection, MirroredSetStillGivesProperRotation) {
  std::mt19937_64 rng(77);
  const Eigen::Matrix3d M = Eigen::Vector3d(1.0, 1.0, -1.0).asDiagonal();
  const RigidTransform T = randomTransform(rng);
  std::vector<PointPair> pairs;
  for (int i = 0; i < 12; ++i) {
    PointPair pp;
    pp.id = i + 1;
    pp.q_cam_m = uniformVec(rng, 0.3);
    pp.p_manip_m = T.R * M * pp.q_cam_m + T.t;  // mirrored, not reachable by any rotation
    pairs.push_back(pp);
  }
  // Precondition: the naive U V^T really is a reflection here.
  ASSERT_LT(naiveSvdRotation(pairs).determinant(), 0.0);

  const RigidFit fit = fitRigidTransform(pairs);
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_NEAR(fit.T_manip_cam3d.R.determinant(), 1.0, 1e-12);
  EXPECT_LT(orthonormalityError(fit.T_manip_cam3d.R), 1e-12);
  EXPECT_GT(fit.rms_m, 1e-3);  // a mirror cannot be fitted exactly by a rotation
  expectLocallyOptimal(fit, pairs, 78);
  // ... and the best proper rotation beats random proper rotations.
  for (int k = 0; k < 500; ++k) {
    EXPECT_GE(rmsForRotation(randomRotation(rng), pairs), fit.rms_m - 1e-12);
  }
}

TEST(Reflection, PlanarMirroredSetFitsExactly) {
  // Planar points mirrored across an in-plane axis: the mirror equals a half-turn about that
  // axis on the plane, so a proper rotation fits exactly, but only if d flips the null axis.
  std::mt19937_64 rng(79);
  const RigidTransform T = randomTransform(rng);
  std::vector<PointPair> pairs;
  for (int i = 0; i < 8; ++i) {
    Eigen::Vector3d q = uniformVec(rng, 0.3);
    q.z() = 0.0;
    PointPair pp;
    pp.id = i + 1;
    pp.q_cam_m = q;
    pp.p_manip_m = T.R * Eigen::Vector3d(q.x(), -q.y(), 0.0) + T.t;
    pairs.push_back(pp);
  }
  const RigidFit fit = fitRigidTransform(pairs);
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_NEAR(fit.T_manip_cam3d.R.determinant(), 1.0, 1e-12);
  EXPECT_LT(orthonormalityError(fit.T_manip_cam3d.R), 1e-12);
  EXPECT_LT(fit.rms_m, 1e-12);
  const Eigen::Matrix3d expected = T.R * Eigen::AngleAxisd(kPi, Eigen::Vector3d::UnitX());
  EXPECT_LT(rotationAngleBetween(fit.T_manip_cam3d.R, expected), 1e-9);
}

TEST(Reflection, PrintedTable3NaiveSvdIsAMirror) {
  // Real data case: with pair 6 as printed the unconstrained optimum is a reflection.
  const auto pairs = table3(false);
  ASSERT_LT(naiveSvdRotation(pairs).determinant(), 0.0);
  const RigidFit fit = fitRigidTransform(pairs);
  ASSERT_TRUE(fit.ok()) << fit.message;
  EXPECT_NEAR(fit.T_manip_cam3d.R.determinant(), 1.0, 1e-12);
  EXPECT_LT(orthonormalityError(fit.T_manip_cam3d.R), 1e-12);
  EXPECT_GT(fit.rms_m, rmsForRotation(naiveSvdRotation(pairs), pairs));
}

// ---------------------------------------------------------------------------------------------
// Degenerate input: a status and a message, never a silent answer

std::vector<PointPair> wellSpread(int n) {
  std::mt19937_64 rng(5);
  const RigidTransform T = randomTransform(rng);
  std::vector<PointPair> pairs;
  for (int i = 0; i < n; ++i) {
    PointPair pp;
    pp.id = i + 1;
    pp.q_cam_m = uniformVec(rng, 0.3);
    pp.p_manip_m = T.apply(pp.q_cam_m);
    pairs.push_back(pp);
  }
  return pairs;
}

TEST(Degenerate, TooFewPairs) {
  for (int n : {0, 1, 2}) {
    const auto pairs = wellSpread(n);
    const RigidFit fit = fitRigidTransform(pairs);
    EXPECT_EQ(fit.status, CalibrationStatus::kTooFewPairs) << n;
    EXPECT_FALSE(fit.ok());
    EXPECT_FALSE(fit.message.empty());
    EXPECT_TRUE(fit.residuals_m.empty());
    const CalibrationResult res = calibrate(pairs, {}, true);
    EXPECT_EQ(res.all_pairs.status, CalibrationStatus::kTooFewPairs);
    EXPECT_TRUE(res.outliers.empty());
    EXPECT_FALSE(res.without_outliers.has_value());
    EXPECT_TRUE(res.used_ids.empty());
  }
  EXPECT_TRUE(fitRigidTransform(wellSpread(3)).ok());
}

TEST(Degenerate, NonFiniteNamesThePairId) {
  auto pairs = wellSpread(5);
  const int ids[] = {10, 11, 3, 12, 13};
  for (std::size_t i = 0; i < pairs.size(); ++i) pairs[i].id = ids[i];
  pairs[2].q_cam_m.y() = std::numeric_limits<double>::quiet_NaN();
  const RigidFit fit = fitRigidTransform(pairs);
  EXPECT_EQ(fit.status, CalibrationStatus::kNonFinite);
  EXPECT_NE(fit.message.find('3'), std::string::npos) << fit.message;
  EXPECT_NE(fit.message.find("id 3"), std::string::npos) << fit.message;
  EXPECT_EQ(calibrate(pairs).all_pairs.status, CalibrationStatus::kNonFinite);

  auto inf_pairs = wellSpread(5);
  inf_pairs[4].id = 42;
  inf_pairs[4].p_manip_m.z() = -std::numeric_limits<double>::infinity();
  const RigidFit inf_fit = fitRigidTransform(inf_pairs);
  EXPECT_EQ(inf_fit.status, CalibrationStatus::kNonFinite);
  EXPECT_NE(inf_fit.message.find("42"), std::string::npos) << inf_fit.message;
}

TEST(Degenerate, CollinearInEitherSet) {
  const Eigen::Vector3d dir = Eigen::Vector3d(1.0, 2.0, -0.5).normalized();
  auto cam_line = wellSpread(6);
  for (std::size_t i = 0; i < cam_line.size(); ++i) {
    cam_line[i].q_cam_m = Eigen::Vector3d(0.1, 0.2, 0.5) + 0.05 * static_cast<double>(i) * dir;
  }
  const RigidFit f1 = fitRigidTransform(cam_line);
  EXPECT_EQ(f1.status, CalibrationStatus::kCollinear);
  EXPECT_NE(f1.message.find("collinear"), std::string::npos) << f1.message;
  EXPECT_NE(f1.message.find("camera"), std::string::npos) << f1.message;

  auto manip_line = wellSpread(6);
  for (std::size_t i = 0; i < manip_line.size(); ++i) {
    // Nearly collinear: 1 nm off a 0.25 m line is still collinear at ratio 1e-6.
    manip_line[i].p_manip_m = 0.05 * static_cast<double>(i) * dir +
                              Eigen::Vector3d(0.0, 0.0, static_cast<double>(i % 2) * 1e-9);
  }
  const RigidFit f2 = fitRigidTransform(manip_line);
  EXPECT_EQ(f2.status, CalibrationStatus::kCollinear);
  EXPECT_NE(f2.message.find("manipulator"), std::string::npos) << f2.message;

  // A thin but clearly 2D set (ratio ~1e-2) is not collinear.
  auto thin = wellSpread(6);
  for (std::size_t i = 0; i < thin.size(); ++i) {
    thin[i].q_cam_m = 0.05 * static_cast<double>(i) * dir +
                      Eigen::Vector3d(0.0, 0.0, static_cast<double>(i % 2) * 1e-3);
  }
  EXPECT_NE(fitRigidTransform(thin).status, CalibrationStatus::kCollinear);
}

TEST(Degenerate, CoincidentPoints) {
  auto pairs = wellSpread(4);
  for (auto& pp : pairs) pp.q_cam_m = Eigen::Vector3d(0.1, -0.2, 0.55);
  const RigidFit fit = fitRigidTransform(pairs);
  EXPECT_EQ(fit.status, CalibrationStatus::kCollinear);
  EXPECT_NE(fit.message.find("coincident"), std::string::npos) << fit.message;
}

TEST(Degenerate, InvalidConfig) {
  EXPECT_TRUE(CalibrationConfig{}.validate().empty());
  std::vector<CalibrationConfig> bad(8);
  bad[0].collinear_ratio = 0.0;
  bad[1].collinear_ratio = std::numeric_limits<double>::quiet_NaN();
  bad[2].min_spread_m = -1.0;
  bad[3].outlier_min_residual_m = -0.01;
  bad[4].outlier_factor = 0.0;
  bad[5].outlier_factor = std::numeric_limits<double>::infinity();
  bad[6].min_pairs_for_outlier_check = 3;
  bad[7].collinear_ratio = 1.5;
  const auto pairs = wellSpread(6);
  for (std::size_t i = 0; i < bad.size(); ++i) {
    EXPECT_FALSE(bad[i].validate().empty()) << i;
    const RigidFit fit = fitRigidTransform(pairs, bad[i]);
    EXPECT_EQ(fit.status, CalibrationStatus::kInvalidConfig) << i;
    EXPECT_EQ(fit.message, bad[i].validate());
    EXPECT_EQ(calibrate(pairs, bad[i], true).all_pairs.status, CalibrationStatus::kInvalidConfig);
  }
}

TEST(Degenerate, StatusNames) {
  const CalibrationStatus all[] = {CalibrationStatus::kOk, CalibrationStatus::kTooFewPairs,
                                   CalibrationStatus::kNonFinite, CalibrationStatus::kCollinear,
                                   CalibrationStatus::kInvalidConfig};
  std::vector<std::string> names;
  for (CalibrationStatus s : all) {
    ASSERT_NE(toString(s), nullptr);
    names.emplace_back(toString(s));
  }
  std::sort(names.begin(), names.end());
  EXPECT_EQ(std::unique(names.begin(), names.end()), names.end());
}

TEST(Degenerate, LeaveOneOutSkipsStructurallyNeededPair) {
  // Three collinear pairs plus one off the line: leaving out the off-line pair leaves a
  // collinear set, so that pair cannot be judged; the rest can, and nothing is flagged.
  std::mt19937_64 rng(9);
  const RigidTransform T = randomTransform(rng);
  std::vector<PointPair> pairs;
  const Eigen::Vector3d q[] = {{0.0, 0.0, 0.5}, {0.1, 0.0, 0.5}, {0.2, 0.0, 0.5}, {0.1, 0.1, 0.5}};
  for (int i = 0; i < 4; ++i) {
    PointPair pp;
    pp.id = i + 1;
    pp.q_cam_m = q[i];
    pp.p_manip_m = T.apply(q[i]);
    pairs.push_back(pp);
  }
  const CalibrationResult res = calibrate(pairs, {}, true);
  ASSERT_TRUE(res.all_pairs.ok()) << res.all_pairs.message;
  EXPECT_TRUE(res.outliers.empty());
  ASSERT_EQ(res.loo_all_pairs.size(), 3u);
  for (const auto& f : res.loo_all_pairs) EXPECT_NE(f.id, 4);
}

// ---------------------------------------------------------------------------------------------
// Outlier detection on synthetic data

TEST(Outlier, DisplacedPairIsFlaggedAndDropRecovers) {
  for (int trial = 0; trial < 30; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    std::mt19937_64 rng(1000 + static_cast<std::uint64_t>(trial));
    const int n = 6 + trial % 15;  // 6..20 pairs
    Synthetic s = makeSynthetic(rng, n, 1e-3);
    const std::size_t bad = static_cast<std::size_t>(rng() % static_cast<std::uint64_t>(n));
    std::normal_distribution<double> n01(0.0, 1.0);
    const Eigen::Vector3d dir = Eigen::Vector3d(n01(rng), n01(rng), n01(rng)).normalized();
    s.pairs[bad].p_manip_m += 0.2 * dir;

    const CalibrationResult res = calibrate(s.pairs, {}, /*drop_outliers=*/true);
    ASSERT_TRUE(res.all_pairs.ok()) << res.all_pairs.message;
    ASSERT_EQ(res.outliers.size(), 1u);
    EXPECT_EQ(res.outliers[0].index, bad);
    EXPECT_EQ(res.outliers[0].id, s.pairs[bad].id);
    EXPECT_GT(res.outliers[0].loo_residual_m, 0.15);

    ASSERT_TRUE(res.without_outliers.has_value());
    ASSERT_TRUE(res.without_outliers->ok()) << res.without_outliers->message;
    std::vector<std::size_t> kept;
    for (std::size_t i = 0; i < s.pairs.size(); ++i) {
      if (i != bad) kept.push_back(i);
    }
    ASSERT_EQ(res.used_ids.size(), kept.size());
    for (std::size_t k = 0; k < kept.size(); ++k) EXPECT_EQ(res.used_ids[k], s.pairs[kept[k]].id);

    const NoiseBound b = noiseBound(s, kept);
    const RigidTransform& T = res.without_outliers->T_manip_cam3d;
    EXPECT_LT(rotationAngleBetween(T.R, s.truth.R), b.angle_rad);
    EXPECT_LT((T.t - s.truth.t).norm(), b.translation_m);
    EXPECT_LE(res.without_outliers->rms_m, b.rms_true_m + 1e-12);
    // The all-pairs fit is visibly pulled by the bad pair.
    EXPECT_GT(res.all_pairs.rms_m, res.without_outliers->rms_m);
  }
}

TEST(Outlier, CleanSetsAreNotFlagged) {
  for (int trial = 0; trial < 30; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    std::mt19937_64 rng(2000 + static_cast<std::uint64_t>(trial));
    const Synthetic s = makeSynthetic(rng, 4 + trial % 17, 1e-3);
    const CalibrationResult res = calibrate(s.pairs, {}, true);
    ASSERT_TRUE(res.all_pairs.ok()) << res.all_pairs.message;
    EXPECT_TRUE(res.outliers.empty());
    ASSERT_TRUE(res.without_outliers.has_value());
    EXPECT_EQ(res.without_outliers->rms_m, res.all_pairs.rms_m);
    EXPECT_EQ(res.used_ids.size(), s.pairs.size());
  }
}

TEST(Outlier, TwoDisplacedPairsBothFlaggedWorstFirst) {
  for (int trial = 0; trial < 10; ++trial) {
    SCOPED_TRACE("trial " + std::to_string(trial));
    std::mt19937_64 rng(3000 + static_cast<std::uint64_t>(trial));
    Synthetic s = makeSynthetic(rng, 10 + trial, 1e-3);
    s.pairs[2].p_manip_m += Eigen::Vector3d(0.0, 0.15, 0.0);
    s.pairs[7].p_manip_m += Eigen::Vector3d(-0.4, 0.0, 0.1);
    const CalibrationResult res = calibrate(s.pairs, {}, true);
    ASSERT_TRUE(res.all_pairs.ok());
    ASSERT_EQ(res.outliers.size(), 2u);
    EXPECT_EQ(res.outliers[0].index, 7u);
    EXPECT_EQ(res.outliers[1].index, 2u);
    ASSERT_TRUE(res.without_outliers.has_value());
    const NoiseBound b = noiseBound(s, [&] {
      std::vector<std::size_t> kept;
      for (std::size_t i = 0; i < s.pairs.size(); ++i) {
        if (i != 2 && i != 7) kept.push_back(i);
      }
      return kept;
    }());
    EXPECT_LT(rotationAngleBetween(res.without_outliers->T_manip_cam3d.R, s.truth.R),
              b.angle_rad);
  }
}

TEST(Outlier, FactorAloneRejectsCorrectedTable3) {
  // Without the 30 mm floor the relative test decides: on the corrected pairs the worst
  // leave-one-out residual (pair 6, 28.1 mm) is below 4 x 9.58 mm, but above 1 x 9.58 mm.
  CalibrationConfig cfg;
  cfg.outlier_min_residual_m = 0.0;
  EXPECT_TRUE(calibrate(table3(true), cfg).outliers.empty());
  cfg.outlier_factor = 1.0;
  EXPECT_FALSE(calibrate(table3(true), cfg).outliers.empty());
}

TEST(Outlier, MinimumResidualFloor) {
  // Nearly noise-free data: factor x RMS is microns, so the absolute floor decides.
  for (double displacement : {0.020, 0.045}) {
    std::mt19937_64 rng(4000);
    Synthetic s = makeSynthetic(rng, 10, 1e-6);
    s.pairs[4].p_manip_m += Eigen::Vector3d(displacement, 0.0, 0.0);
    const CalibrationResult res = calibrate(s.pairs);
    if (displacement < 0.030) {
      EXPECT_TRUE(res.outliers.empty()) << displacement;
    } else {
      ASSERT_EQ(res.outliers.size(), 1u) << displacement;
      EXPECT_EQ(res.outliers[0].index, 4u);
    }
  }
}

TEST(Outlier, MinPairsForOutlierCheck) {
  // Four exact pairs, one displaced by 0.2 m: checked at the default (4), not when 5 are needed.
  std::mt19937_64 rng(4100);
  Synthetic s = makeSynthetic(rng, 4, 0.0);
  s.pairs[1].p_manip_m += Eigen::Vector3d(0.0, 0.0, 0.2);
  const CalibrationResult res = calibrate(s.pairs, {}, true);
  ASSERT_EQ(res.outliers.size(), 1u);
  EXPECT_EQ(res.outliers[0].index, 1u);
  ASSERT_TRUE(res.without_outliers.has_value());
  EXPECT_LT(res.without_outliers->rms_m, 1e-9);
  EXPECT_LT(rotationAngleBetween(res.without_outliers->T_manip_cam3d.R, s.truth.R), 1e-9);
  CalibrationConfig cfg;
  cfg.min_pairs_for_outlier_check = 5;
  EXPECT_TRUE(calibrate(s.pairs, cfg).outliers.empty());
}

TEST(Outlier, StopsWithThreePairsLeft) {
  // Wildly inconsistent data must not be whittled below three pairs.
  std::mt19937_64 rng(31);
  std::vector<PointPair> pairs;
  for (int i = 0; i < 7; ++i) {
    PointPair pp;
    pp.id = i + 1;
    pp.q_cam_m = uniformVec(rng, 0.3);
    pp.p_manip_m = uniformVec(rng, 0.3);  // unrelated to q
    pairs.push_back(pp);
  }
  const CalibrationResult res = calibrate(pairs, {}, true);
  ASSERT_TRUE(res.all_pairs.ok());
  EXPECT_LE(res.outliers.size(), pairs.size() - 3);
  ASSERT_TRUE(res.without_outliers.has_value());
  EXPECT_TRUE(res.without_outliers->ok());
  EXPECT_GE(res.used_ids.size(), 3u);
  EXPECT_EQ(res.used_ids.size() + res.outliers.size(), pairs.size());
}


// ---- The static 2D-camera calibration (mode none): x_2d -> M along a line per face ----

using billetmark::pipeline::fitStaticLine;
using billetmark::pipeline::ontoChalkPlane;
using billetmark::pipeline::StaticLineFit;

TEST(StaticLine, RecoversTheLineAndItsResiduals) {
  const Eigen::Vector3d origin(-0.0312, 0.0021, -0.7701);
  const Eigen::Vector3d direction = Eigen::Vector3d(0.70, 0.01, -0.71).normalized();
  std::vector<double> x = {0.024, 0.069, 0.115, 0.030, 0.092};
  std::vector<Eigen::Vector3d> p;
  for (double xi : x) p.push_back(origin + xi * direction);
  const StaticLineFit exact = fitStaticLine(x, p);
  ASSERT_TRUE(exact.ok()) << exact.message;
  EXPECT_LT((exact.origin_m - origin).norm(), 1e-12);
  EXPECT_LT((exact.direction - direction).norm(), 1e-12);
  EXPECT_LT(exact.rms_m, 1e-12);
  EXPECT_NEAR(exact.x_span_m, 0.091, 1e-12);
  // One point 3 mm off the line across it: its residual is the largest, and the RMS follows.
  const Eigen::Vector3d off = direction.unitOrthogonal() * 0.003;
  p[1] += off;  // the middle point: least squares takes up little of it
  const StaticLineFit one_off = fitStaticLine(x, p);
  ASSERT_TRUE(one_off.ok());
  ASSERT_EQ(one_off.residuals_m.size(), 5u);
  const auto worst = std::max_element(one_off.residuals_m.begin(), one_off.residuals_m.end());
  EXPECT_EQ(worst - one_off.residuals_m.begin(), 1);
  EXPECT_GT(*worst, 0.002);
  EXPECT_LT(*worst, 0.003);
  double ss = 0;
  for (double r : one_off.residuals_m) ss += r * r;
  EXPECT_NEAR(one_off.rms_m, std::sqrt(ss / 5.0), 1e-15);
}

TEST(StaticLine, RefusesWhatDoesNotDetermineALine) {
  const Eigen::Vector3d p0(0, 0, -0.8), p1(0.05, 0, -0.85);
  EXPECT_NE(fitStaticLine({0.02}, {p0}).message.find("at least 2"), std::string::npos);
  EXPECT_NE(fitStaticLine({0.02, 0.07}, {p0}).message.find("2 x_2d values for 1 points"), std::string::npos);
  const StaticLineFit same_x = fitStaticLine({0.050, 0.052}, {p0, p1});
  EXPECT_FALSE(same_x.ok());
  EXPECT_NE(same_x.message.find("span 2 mm"), std::string::npos) << same_x.message;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  EXPECT_NE(fitStaticLine({0.02, nan}, {p0, p1}).message.find("pair 2 is not finite"), std::string::npos);
  EXPECT_NE(fitStaticLine({0.02, 0.07}, {p0, Eigen::Vector3d(nan, 0, 0)}).message.find("pair 2"), std::string::npos);
}

TEST(StaticLine, MarksAlongTheBilletLandOnTheChalkPlane) {
  // The 3D camera's y_3d is the travel; T maps y_3d = 0 to where the chalk meets the flaw.
  RigidTransform T;
  T.R = Eigen::AngleAxisd(0.4, Eigen::Vector3d(0.2, -1, 0.5).normalized()).toRotationMatrix();
  T.t = Eigen::Vector3d(0.134, -0.784, -0.074);
  const Eigen::Vector3d q(0.031, 0.0, 0.55);  // on y_3d = 0
  for (double along : {-0.2, 0.0, 0.15}) {
    double a = 1.0;
    const Eigen::Vector3d p = T.apply(q + Eigen::Vector3d(0, along, 0));
    const Eigen::Vector3d on = ontoChalkPlane(T, p, &a);
    EXPECT_NEAR(a, along, 1e-12);
    EXPECT_LT((on - T.apply(q)).norm(), 1e-12);
  }
}

}  // namespace
