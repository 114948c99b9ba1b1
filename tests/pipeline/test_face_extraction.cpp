// Face extraction (Fig. 6) and the projection method (Eqs. 4-5) on analytic frames: accuracy of
// both implementations, their agreement, and every failure the result names.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "face_test_support.hpp"
#include "pipeline/face_extraction.hpp"
#include "pipeline/projection.hpp"

namespace billetmark {
namespace {

using pipeline::Face;
using pipeline::FaceExtractionMethod;
using pipeline::FaceExtractionStatus;
using testing::exactFace;
using testing::testScene;
using testing::toCloud;

constexpr double kDeg = 3.14159265358979323846 / 180.0;

double percentile(std::vector<double> v, double q) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::ceil(q * static_cast<double>(v.size())) - 1)];
}

double angleDeg(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) / kDeg;
}

/// Random poses over the ranges: roll +-10 deg, lateral +-30 mm, height +-20 mm,
/// yaw +-2 deg.
std::vector<sim::BilletPoseOffset> randomPoses(int n, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  auto u = [&](double lo, double hi) {
    return lo + (hi - lo) * (static_cast<double>(rng() >> 11) * 0x1.0p-53);
  };
  std::vector<sim::BilletPoseOffset> poses;
  // The corners of the range first, then random poses inside it.
  for (double roll : {-10.0, 10.0})
    poses.push_back({roll * kDeg, 2.0 * kDeg * (roll > 0 ? 1 : -1), 0.03 * (roll > 0 ? -1 : 1), 0.02});
  while (static_cast<int>(poses.size()) < n)
    poses.push_back({u(-10, 10) * kDeg, u(-2, 2) * kDeg, u(-0.03, 0.03), u(-0.02, 0.02)});
  return poses;
}

struct Errors {
  std::vector<double> point_mm, normal_deg;
  std::vector<double> roll_deg, yaw_deg, lateral_mm, height_mm;
};

/// Extracts `frame` with `method` and adds the errors against the exact geometry.
void measure(const sim::AnalyticCloud& frame, FaceExtractionMethod method, Errors& e,
             std::vector<Eigen::Vector3d>* points = nullptr) {
  const auto extractor = pipeline::makeFaceExtractor(method);
  const pipeline::FaceExtractionResult r = extractor->extract(toCloud(frame.frame));
  ASSERT_TRUE(r.ok()) << pipeline::toString(r.status) << ": " << r.message;
  for (Face f : {Face::kA, Face::kB}) {
    const sim::FaceTruth& truth = f == Face::kA ? frame.face_a : frame.face_b;
    e.normal_deg.push_back(angleDeg(r.face(f).plane.normal, truth.normal));
    for (double x2d_mm : {0.0, 20.0, 45.0, 70.0, 95.0, 120.0, 140.0}) {
      const auto got = pipeline::projectFlawStart(r.face(f), f, x2d_mm * 1e-3);
      const auto want = pipeline::projectFlawStart(exactFace(truth), f, x2d_mm * 1e-3);
      ASSERT_TRUE(got.ok && want.ok) << got.message << want.message;
      e.point_mm.push_back((got.point_cam_m - want.point_cam_m).norm() * 1e3);
      if (points) points->push_back(got.point_cam_m);
    }
  }
  e.roll_deg.push_back(std::abs(r.pose.roll_rad - frame.pose.roll_rad) / kDeg);
  e.yaw_deg.push_back(std::abs(r.pose.yaw_rad - frame.pose.yaw_rad) / kDeg);
  e.lateral_mm.push_back(std::abs(r.pose.lateral_m - frame.pose.lateral_m) * 1e3);
  e.height_mm.push_back(std::abs(r.pose.height_m - frame.pose.height_m) * 1e3);
}

class FaceExtractionAccuracy : public ::testing::TestWithParam<FaceExtractionMethod> {};

// 0.1 mm noise, 1% outliers, 5% dropouts (the generator's defaults, with flying pixels and
// grazing dropouts on) over the pose ranges: p95 of the located point <= 0.3 mm, normals within
// 0.2 deg.
TEST_P(FaceExtractionAccuracy, LocatedPointAndNormalsOverPoseRange) {
  const FaceExtractionMethod method = GetParam();
  const int n = method == FaceExtractionMethod::kFast ? 40 : 16;
  sim::AnalyticSceneConfig scene = testScene();
  ASSERT_DOUBLE_EQ(scene.noise_sigma_m, 1e-4);
  ASSERT_DOUBLE_EQ(scene.outlier_fraction, 0.01);
  ASSERT_DOUBLE_EQ(scene.dropout_fraction, 0.05);
  Errors e;
  std::uint64_t seed = 100;
  for (const auto& pose : randomPoses(n, 7)) {
    const sim::AnalyticCloud frame = sim::renderAnalyticCloud(scene, pose, ++seed);
    ASSERT_TRUE(frame.error.empty()) << frame.error;
    measure(frame, method, e);
    if (HasFatalFailure()) return;
  }
  const double p95 = percentile(e.point_mm, 0.95);
  const double max_normal = *std::max_element(e.normal_deg.begin(), e.normal_deg.end());
  std::printf("[%s] %d frames: located point p50 %.3f p95 %.3f max %.3f mm; normal max %.4f deg;"
              " pose p95: roll %.3f deg yaw %.3f deg lateral %.3f mm height %.3f mm\n",
              pipeline::toString(method), n, percentile(e.point_mm, 0.5), p95,
              percentile(e.point_mm, 1.0), max_normal, percentile(e.roll_deg, 0.95),
              percentile(e.yaw_deg, 0.95), percentile(e.lateral_mm, 0.95),
              percentile(e.height_mm, 0.95));
  EXPECT_LE(p95, 0.3);
  EXPECT_LE(max_normal, 0.2);
  EXPECT_LE(percentile(e.roll_deg, 0.95), 0.2);
  EXPECT_LE(percentile(e.yaw_deg, 0.95), 0.3);
  EXPECT_LE(percentile(e.lateral_mm, 0.95), 0.3);
  EXPECT_LE(percentile(e.height_mm, 0.95), 0.3);
}

INSTANTIATE_TEST_SUITE_P(Methods, FaceExtractionAccuracy,
                         ::testing::Values(FaceExtractionMethod::kFast,
                                           FaceExtractionMethod::kPaper),
                         [](const auto& info) { return std::string(pipeline::toString(info.param)); });

// The two implementations agree within 0.2 mm on the same clouds.
TEST(FaceExtraction, FastAgreesWithPaper) {
  const sim::AnalyticSceneConfig scene = testScene();
  double worst = 0.0;
  std::uint64_t seed = 500;
  for (const auto& pose : randomPoses(8, 11)) {
    const sim::AnalyticCloud frame = sim::renderAnalyticCloud(scene, pose, ++seed);
    Errors ef, ep;
    std::vector<Eigen::Vector3d> pf, pp;
    measure(frame, FaceExtractionMethod::kFast, ef, &pf);
    measure(frame, FaceExtractionMethod::kPaper, ep, &pp);
    if (HasFatalFailure()) return;
    ASSERT_EQ(pf.size(), pp.size());
    for (std::size_t i = 0; i < pf.size(); ++i) worst = std::max(worst, (pf[i] - pp[i]).norm() * 1e3);
  }
  std::printf("fast vs paper: largest difference of the located point %.3f mm\n", worst);
  EXPECT_LE(worst, 0.2);
}

// The pose refresh fits a cloud decimated by 2 (every second pixel and row) with the settings
// scaled to it: the billet's pose comes out as from the full cloud, over the pose range.
TEST(FaceExtraction, EverySecondPixelGivesTheFullFramesPose) {
  const sim::AnalyticSceneConfig scene = testScene();
  const pipeline::FaceExtractionConfig c;
  const auto full = pipeline::makeFaceExtractor(FaceExtractionMethod::kFast, c);
  const auto half = pipeline::makeFaceExtractor(FaceExtractionMethod::kFast, c.decimatedBy(2));
  double ridge_mm = 0.0, centre_mm = 0.0, normal_deg = 0.0, roll_deg = 0.0;
  std::uint64_t seed = 700;
  for (const auto& pose : randomPoses(8, 23)) {
    const sim::AnalyticCloud frame = sim::renderAnalyticCloud(scene, pose, ++seed);
    const pipeline::PointCloud cloud = toCloud(frame.frame);
    const auto a = full->extract(cloud);
    const auto b = half->extract(pipeline::decimated(cloud, 2));
    ASSERT_TRUE(a.ok()) << a.message;
    ASSERT_TRUE(b.ok()) << b.message;
    ridge_mm = std::max(ridge_mm, (a.pose.ridge_at_y0 - b.pose.ridge_at_y0).norm() * 1e3);
    centre_mm = std::max(centre_mm, (a.pose.centre_at_y0 - b.pose.centre_at_y0).norm() * 1e3);
    normal_deg = std::max({normal_deg, angleDeg(a.a.plane.normal, b.a.plane.normal),
                           angleDeg(a.b.plane.normal, b.b.plane.normal)});
    roll_deg = std::max(roll_deg, std::abs(a.pose.roll_rad - b.pose.roll_rad) / kDeg);
  }
  std::printf("every second pixel against every pixel: ridge %.4f mm, centre %.4f mm, normals %.4f deg, roll %.4f deg\n",
              ridge_mm, centre_mm, normal_deg, roll_deg);
  // Measured: 0.004 mm, 0.002 mm, 0.008 deg, 0.001 deg.
  EXPECT_LE(ridge_mm, 0.02);
  EXPECT_LE(centre_mm, 0.02);
  EXPECT_LE(normal_deg, 0.03);
  EXPECT_LE(roll_deg, 0.01);
  const pipeline::FaceExtractionConfig same = c.decimatedBy(1);
  EXPECT_EQ(same.min_face_inliers, c.min_face_inliers);
  EXPECT_EQ(c.decimatedBy(2).min_face_inliers, c.min_face_inliers / 4);
  EXPECT_EQ(c.decimatedBy(2).validate(), "");
}

// Without sensor effects the fast path recovers the exact geometry to a fraction of a pixel.
TEST(FaceExtraction, ExactFrameNominalPose) {
  const sim::AnalyticSceneConfig scene = sim::withoutSensorEffects(testScene());
  const sim::AnalyticCloud frame = sim::renderAnalyticCloud(scene, {}, 1);
  const auto r = pipeline::makeFaceExtractor(FaceExtractionMethod::kFast)->extract(toCloud(frame.frame));
  ASSERT_TRUE(r.ok()) << r.message;
  EXPECT_LT(angleDeg(r.a.plane.normal, frame.face_a.normal), 1e-3);
  EXPECT_LT(angleDeg(r.b.plane.normal, frame.face_b.normal), 1e-3);
  EXPECT_NEAR(r.pose.ridge_at_y0.x(), frame.ridge_at_y0.x(), 1e-5);
  EXPECT_NEAR(r.pose.ridge_at_y0.z(), frame.ridge_at_y0.z(), 1e-5);
  EXPECT_NEAR(r.a.x_max_m, frame.face_a.xmax_at_y0.x(), 1e-5);  // A's x_max is the ridge
  EXPECT_NEAR(r.b.x_min_m, frame.face_b.xmin_at_y0.x(), 1e-5);  // B's x_min is the ridge
  // Outer edges: within half a pixel (about 0.25 mm at that depth).
  EXPECT_NEAR(r.a.x_min_m, frame.face_a.xmin_at_y0.x(), 2.5e-4);
  EXPECT_NEAR(r.b.x_max_m, frame.face_b.xmax_at_y0.x(), 2.5e-4);
  EXPECT_NEAR(r.a.width_m, 0.140, 5e-4);
  EXPECT_NEAR(r.b.width_m, 0.140, 5e-4);
  EXPECT_NEAR(r.pose.roll_rad, 0.0, 1e-5);
  EXPECT_NEAR(r.pose.lateral_m, 0.0, 1e-5);
  EXPECT_NEAR(r.pose.height_m, 0.0, 1e-5);
  ASSERT_EQ(r.timings.size(), 5u);
  for (const auto& t : r.timings) EXPECT_GE(t.ms, 0.0) << t.step;
}

// An unorganized cloud (valid points only) is gridded and extracted like the organized one.
TEST(FaceExtraction, UnorganizedCloud) {
  const sim::AnalyticCloud frame =
      sim::renderAnalyticCloud(testScene(), {4 * kDeg, 0.5 * kDeg, 0.01, -0.005}, 3);
  pipeline::PointCloud organized = toCloud(frame.frame), flat;
  for (const auto& p : organized.points)
    if (pipeline::isValidPoint(p)) flat.points.push_back(p);
  flat.width = static_cast<int>(flat.points.size());
  flat.height = 1;
  for (auto method : {FaceExtractionMethod::kFast, FaceExtractionMethod::kPaper}) {
    const auto r = pipeline::makeFaceExtractor(method)->extract(flat);
    ASSERT_TRUE(r.ok()) << pipeline::toString(method) << ": " << r.message;
    for (Face f : {Face::kA, Face::kB}) {
      const sim::FaceTruth& t = f == Face::kA ? frame.face_a : frame.face_b;
      const auto got = pipeline::projectFlawStart(r.face(f), f, 0.07);
      const auto want = pipeline::projectFlawStart(exactFace(t), f, 0.07);
      EXPECT_LT((got.point_cam_m - want.point_cam_m).norm(), 5e-4) << pipeline::toString(method);
    }
  }
}

// The same frame twice gives the same answer (fixed RANSAC seed).
TEST(FaceExtraction, Deterministic) {
  const sim::AnalyticCloud frame = sim::renderAnalyticCloud(testScene(), {3 * kDeg, 0, 0, 0}, 9);
  const pipeline::PointCloud cloud = toCloud(frame.frame);
  const auto x = pipeline::makeFaceExtractor(FaceExtractionMethod::kFast);
  const auto r1 = x->extract(cloud), r2 = x->extract(cloud);
  ASSERT_TRUE(r1.ok() && r2.ok());
  EXPECT_EQ(r1.a.plane.normal, r2.a.plane.normal);
  EXPECT_EQ(r1.b.x_max_m, r2.b.x_max_m);
  EXPECT_EQ(r1.a.inliers, r2.a.inliers);
}

// ---- Every failure the result names, for both methods.

class FaceExtractionFailures : public ::testing::TestWithParam<FaceExtractionMethod> {
 protected:
  pipeline::FaceExtractionResult run(const pipeline::PointCloud& cloud,
                                     const pipeline::FaceExtractionConfig& c = {}) {
    return pipeline::makeFaceExtractor(GetParam(), c)->extract(cloud);
  }
  sim::AnalyticCloud nominal(const sim::BilletPoseOffset& pose = {}) {
    return sim::renderAnalyticCloud(testScene(), pose, 21);
  }
};

TEST_P(FaceExtractionFailures, EmptyCloud) {
  const auto r = run(pipeline::PointCloud{});
  EXPECT_EQ(r.status, FaceExtractionStatus::kNoCloud);
  EXPECT_FALSE(r.message.empty());
}

TEST_P(FaceExtractionFailures, AllNaNCloud) {
  pipeline::PointCloud c = toCloud(nominal().frame);
  for (auto& p : c.points) p = Eigen::Vector3f::Constant(std::nanf(""));
  const auto r = run(c);
  EXPECT_EQ(r.status, FaceExtractionStatus::kNoCloud);
  EXPECT_NE(r.message.find("valid"), std::string::npos) << r.message;
}

TEST_P(FaceExtractionFailures, NothingInCropBox) {
  pipeline::PointCloud c = toCloud(nominal().frame);
  for (auto& p : c.points) p *= 3.0f;  // everything 1.6 m and farther
  EXPECT_EQ(run(c).status, FaceExtractionStatus::kEmptyCrop);
}

TEST_P(FaceExtractionFailures, FaceBMissing) {
  const sim::AnalyticCloud f = nominal();
  pipeline::PointCloud c = toCloud(f.frame);
  for (std::size_t i = 0; i < c.size(); ++i)
    if (f.surface[i] == sim::SurfaceLabel::kFaceB) c.points[i] = Eigen::Vector3f::Constant(std::nanf(""));
  const auto r = run(c);
  EXPECT_EQ(r.status, FaceExtractionStatus::kFaceMissing);
  EXPECT_NE(r.message.find("face B"), std::string::npos) << r.message;
}

TEST_P(FaceExtractionFailures, TooFewInliers) {
  pipeline::FaceExtractionConfig cfg;
  cfg.min_face_inliers = 10'000'000;
  const auto r = run(toCloud(nominal().frame), cfg);
  EXPECT_EQ(r.status, FaceExtractionStatus::kTooFewInliers);
}

TEST_P(FaceExtractionFailures, FacesNotAtRightAngles) {
  // A roof of two planes 100 degrees apart (each 50 deg from the vertical): not a square billet.
  pipeline::PointCloud c = toCloud(nominal().frame);
  const double t = std::tan(40.0 * kDeg);  // slope of a plane 50 deg from the vertical normal
  const auto& k = *c.intrinsics;
  for (int v = 0; v < c.height; ++v)
    for (int u = 0; u < c.width; ++u) {
      const double a = (u - k.cx_px) / k.fx_px, b = (v - k.cy_px) / k.fy_px;
      // z = 0.55 + t |x|  intersected with the ray (a z, b z, z).
      const double z = 0.55 / (1.0 - t * std::abs(a));
      c.points[static_cast<std::size_t>(v) * c.width + u] =
          Eigen::Vector3f(static_cast<float>(a * z), static_cast<float>(b * z), static_cast<float>(z));
    }
  const auto r = run(c);
  EXPECT_EQ(r.status, FaceExtractionStatus::kBadAngle) << r.message;
}

TEST_P(FaceExtractionFailures, OuterEdgeOccluded) {
  // Something nearer the camera covers the outer 30 mm of face A around y = 0.
  const sim::AnalyticCloud f = nominal();
  pipeline::PointCloud c = toCloud(f.frame);
  const double x_cut = f.face_a.xmin_at_y0.x() + 0.03;
  for (auto& p : c.points)
    if (pipeline::isValidPoint(p) && p.x() < x_cut && std::abs(p.y()) < 0.1)
      p *= 0.45f / p.z();  // moved along its ray to 0.45 m: in front of the billet
  const auto r = run(c);
  EXPECT_EQ(r.status, FaceExtractionStatus::kFaceOccluded) << r.message;
  EXPECT_NE(r.message.find("face A"), std::string::npos) << r.message;
}

TEST_P(FaceExtractionFailures, FaceRunsOffTheImage) {
  // A 300 px wide window sees only the middle of the billet.
  sim::AnalyticSceneConfig scene = testScene(300, 320);
  const sim::AnalyticCloud f = sim::renderAnalyticCloud(scene, {}, 5);
  const auto r = run(toCloud(f.frame));
  EXPECT_EQ(r.status, FaceExtractionStatus::kFaceOccluded) << r.message;
}

TEST_P(FaceExtractionFailures, InvalidConfig) {
  pipeline::FaceExtractionConfig cfg;
  cfg.crop_z_max_m = 0.1;  // below crop_z_min_m
  const auto r = run(toCloud(nominal().frame), cfg);
  EXPECT_EQ(r.status, FaceExtractionStatus::kInvalidConfig);
  EXPECT_NE(r.message.find("crop_z"), std::string::npos) << r.message;
}

INSTANTIATE_TEST_SUITE_P(Methods, FaceExtractionFailures,
                         ::testing::Values(FaceExtractionMethod::kFast,
                                           FaceExtractionMethod::kPaper),
                         [](const auto& info) { return std::string(pipeline::toString(info.param)); });

}  // namespace
}  // namespace billetmark
