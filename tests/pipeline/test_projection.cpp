// The projection method (Eqs. 4-5): worked example, the paper's Table 4, round trips, refusals.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>

#include "pipeline/projection.hpp"

namespace billetmark::pipeline {
namespace {

/// A face on y_3d = 0 between two points (x, z), plane containing the y axis direction.
FaceFit faceBetween(double x0, double z0, double x1, double z1) {
  FaceFit f;
  f.found = true;
  const Eigen::Vector3d d = Eigen::Vector3d(x1 - x0, 0.0, z1 - z0).normalized();
  Eigen::Vector3d n(d.z(), 0.0, -d.x());
  if (n.z() > 0.0) n = -n;
  f.plane.normal = n;
  f.plane.offset_m = -n.dot(Eigen::Vector3d(x0, 0.0, z0));
  f.x_min_m = std::min(x0, x1);
  f.x_max_m = std::max(x0, x1);
  f.width_x_m = f.x_max_m - f.x_min_m;
  f.edge_min_at_y0 = x0 < x1 ? Eigen::Vector3d(x0, 0.0, z0) : Eigen::Vector3d(x1, 0.0, z1);
  f.edge_max_at_y0 = x0 < x1 ? Eigen::Vector3d(x1, 0.0, z1) : Eigen::Vector3d(x0, 0.0, z0);
  f.width_m = std::hypot(x1 - x0, z1 - z0);
  return f;
}

ProjectionConfig measured() {
  ProjectionConfig c;
  c.scale = ProjectionScale::kMeasured;
  return c;
}

TEST(Projection, WorkedExampleEq5) {
  // Face from x = -0.099 (z = 0.649) to the ridge x = 0 (z = 0.55): L' = 99 mm.
  const FaceFit a = faceBetween(-0.099, 0.649, 0.0, 0.55);
  const ProjectionResult r = projectFlawStart(a, Face::kA, 0.035, measured());  // x_2d = 35 mm of L = 140
  ASSERT_TRUE(r.ok) << r.message;
  // x' = x_max - x_2d L' / L = 0 - 0.035 * 0.099 / 0.140 = -0.02475
  EXPECT_NEAR(r.point_cam_m.x(), -0.02475, 1e-12);
  EXPECT_DOUBLE_EQ(r.point_cam_m.y(), 0.0);
  EXPECT_NEAR(r.point_cam_m.z(), 0.55 + 0.02475, 1e-12);  // 45 degree face
  EXPECT_NEAR(r.width_x_m, 0.099, 1e-12);
}

// The outer edge as the 3D camera found it, a pixel short of the sharp corner (0.6 mm along the
// face): Eq. 4's scale shrinks with it, and a flaw near that edge moves by most of the pixel;
// counted from the ridge at the nominal width, it does not move.
TEST(Projection, NominalScaleCountsFromTheRidgeWhateverTheOuterEdgeFound) {
  const double c = std::sqrt(0.5), L = 0.140, short_by = 0.0006;
  const FaceFit exact = faceBetween(-L * c, 0.55 + L * c, 0.0, 0.55);
  const FaceFit shorter = faceBetween(-(L - short_by) * c, 0.55 + (L - short_by) * c, 0.0, 0.55);
  const double x2d = 0.125;
  const ProjectionResult truth = projectFlawStart(exact, Face::kA, x2d, measured());
  const ProjectionResult eq4 = projectFlawStart(shorter, Face::kA, x2d, measured());
  const ProjectionResult nominal = projectFlawStart(shorter, Face::kA, x2d);
  ASSERT_TRUE(truth.ok && eq4.ok && nominal.ok);
  EXPECT_NEAR(truth.point_cam_m.x(), -x2d * c, 1e-12);
  // Eq. 4: off by x2d / L of the shortfall, across the face.
  EXPECT_NEAR((eq4.point_cam_m - truth.point_cam_m).norm(), x2d / L * short_by, 1e-9);
  EXPECT_NEAR((nominal.point_cam_m - truth.point_cam_m).norm(), 0.0, 1e-12);
  EXPECT_NEAR(nominal.width_x_m, L * c, 1e-12);
  // Face B counts from its outer corner (edge_b = x_max): from the ridge that is L - x_2d.
  const FaceFit b = faceBetween(0.0, 0.55, (L - short_by) * c, 0.55 + (L - short_by) * c);
  const ProjectionResult rb = projectFlawStart(b, Face::kB, 0.030);
  ASSERT_TRUE(rb.ok);
  EXPECT_NEAR(rb.point_cam_m.x(), (L - 0.030) * c, 1e-12);
  EXPECT_NEAR(x2dFromProjected(b, Face::kB, rb.point_cam_m.x()), 0.030, 1e-12);
}

TEST(Projection, ScaleNamesParse) {
  ProjectionScale s = ProjectionScale::kMeasured;
  EXPECT_TRUE(parseProjectionScale("nominal", s));
  EXPECT_EQ(s, ProjectionScale::kNominal);
  EXPECT_TRUE(parseProjectionScale(toString(ProjectionScale::kMeasured), s));
  EXPECT_EQ(s, ProjectionScale::kMeasured);
  EXPECT_FALSE(parseProjectionScale("metric", s));
}

TEST(Projection, ReferenceEdgeIsConfigurablePerFace) {
  const FaceFit b = faceBetween(0.0, 0.55, 0.099, 0.649);
  ProjectionConfig cfg = measured();
  const ProjectionResult from_max = projectFlawStart(b, Face::kB, 0.0, cfg);
  cfg.edge_b = ReferenceEdge::kXMin;
  const ProjectionResult from_min = projectFlawStart(b, Face::kB, 0.0, cfg);
  ASSERT_TRUE(from_max.ok && from_min.ok);
  EXPECT_NEAR(from_max.point_cam_m.x(), 0.099, 1e-12);  // x_2d = 0 at x_max
  EXPECT_NEAR(from_min.point_cam_m.x(), 0.0, 1e-12);    // x_2d = 0 at x_min
  // Face A keeps its own edge.
  const FaceFit a = faceBetween(-0.099, 0.649, 0.0, 0.55);
  EXPECT_NEAR(projectFlawStart(a, Face::kA, 0.0, cfg).point_cam_m.x(), 0.0, 1e-12);
}

TEST(Projection, RoundTripWithInverse) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0.0, 0.14);
  const FaceFit a = faceBetween(-0.095, 0.66, 0.004, 0.548);
  for (ReferenceEdge e : {ReferenceEdge::kXMax, ReferenceEdge::kXMin})
  for (ProjectionScale sc : {ProjectionScale::kMeasured, ProjectionScale::kNominal}) {
    ProjectionConfig cfg;
    cfg.edge_a = e;
    cfg.scale = sc;
    for (int i = 0; i < 200; ++i) {
      const double x2d = u(rng);
      const ProjectionResult r = projectFlawStart(a, Face::kA, x2d, cfg);
      ASSERT_TRUE(r.ok);
      EXPECT_NEAR(x2dFromProjected(a, Face::kA, r.point_cam_m.x(), cfg), x2d, 1e-12);
      EXPECT_NEAR(a.plane.signedDistance(r.point_cam_m), 0.0, 1e-12);  // on the face
    }
  }
}

// The paper's Table 4 mapped back into the 3D camera frame with its own R, t. On face A the five
// rows lie on one line, x = -2.32 - 0.620 x_2d, z = 512.7 + 0.580 x_2d (mm): Eq. 5 counting
// x_2d from x_max, on a face spanning that line over L = 140 mm, reproduces them. Face B's rows
// lie on one face line too, but not monotonically in x_2d (x_2d = 73 maps to x = 38.8 mm, 81 to
// 44.3 mm): each trial had its own pose, so Table 4 fixes no single x_max, L' for face B.
TEST(Projection, ReproducesTable4FaceA) {
  Eigen::Matrix3d R;
  R << 0.9407, -0.0332, -0.3376, 0.0195, -0.9882, 0.1516, -0.3387, -0.1492, -0.9290;
  const Eigen::Vector3d t(134.3108, -783.6481, -74.1692);
  struct Row { char face; double x2d, xm, ym, zm; };
  const Row rows[] = {{'A', 55, -83.8226, -701.789, -567.817}, {'B', 81, -9.03072, -699.722, -598.169},
                      {'A', 58, -86.1592, -701.561, -568.805}, {'B', 73, -12.1695, -700.716, -590.882},
                      {'A', 71, -96.2829, -700.575, -573.082}, {'B', 22, 10.9795, -693.383, -644.617},
                      {'A', 34, -67.4687, -703.382, -560.907}, {'B', 46, 3.5686, -695.73, -627.413},
                      {'A', 92, -112.637, -698.982, -579.992}};  // row 10 came from the descriptor
  const FaceFit a = faceBetween(-2.32e-3 - 0.620 * 0.140, (512.7 + 0.580 * 140) * 1e-3, -2.32e-3, 512.7e-3);
  std::vector<Eigen::Vector3d> face_b;
  for (const Row& row : rows) {
    const Eigen::Vector3d q = R.transpose() * (Eigen::Vector3d(row.xm, row.ym, row.zm) - t);
    EXPECT_NEAR(q.y(), 0.0, 0.01) << "x2d=" << row.x2d;  // y_3d = 0, as the paper sets it
    if (row.face == 'B') {
      face_b.push_back(q);
      continue;
    }
    const ProjectionResult r = projectFlawStart(a, Face::kA, row.x2d * 1e-3, measured());
    ASSERT_TRUE(r.ok) << r.message;
    EXPECT_NEAR(r.point_cam_m.x() * 1e3, q.x(), 0.1) << "A x2d=" << row.x2d;
    EXPECT_NEAR(r.point_cam_m.z() * 1e3, q.z(), 0.1) << "A x2d=" << row.x2d;
  }
  // Face B: the four points on one line of the x-z plane, 88-92 degrees from face A's.
  const Eigen::Vector3d d = (face_b[2] - face_b[0]).normalized();  // x2d 22 -> 73
  for (const auto& q : face_b) {
    const Eigen::Vector3d off = q - face_b[0];
    EXPECT_LT((off - off.dot(d) * d).norm(), 1.0);
  }
  const Eigen::Vector3d da = Eigen::Vector3d(-0.620, 0.0, 0.580).normalized();
  EXPECT_NEAR(std::acos(std::abs(da.dot(d))) * 180.0 / 3.14159265358979323846, 90.0, 2.5);
}

TEST(Projection, RefusesWhatItCannotProject) {
  const FaceFit a = faceBetween(-0.099, 0.649, 0.0, 0.55);
  EXPECT_FALSE(projectFlawStart(a, Face::kA, -0.01).ok);  // before the edge
  EXPECT_FALSE(projectFlawStart(a, Face::kA, 0.15).ok);   // beyond the face
  EXPECT_FALSE(projectFlawStart(a, Face::kA, std::nan("")).ok);
  EXPECT_TRUE(projectFlawStart(a, Face::kA, 0.1415).ok);  // within the 2 mm tolerance
  FaceFit missing;
  const ProjectionResult r = projectFlawStart(missing, Face::kB, 0.05);
  EXPECT_FALSE(r.ok);
  EXPECT_NE(r.message.find("face B"), std::string::npos);
  ProjectionConfig bad;
  bad.face_width_m = 0.0;
  EXPECT_FALSE(projectFlawStart(a, Face::kA, 0.05, bad).ok);
}

TEST(Projection, ValidateMessages) {
  ProjectionConfig c;
  EXPECT_TRUE(c.validate().empty());
  c.face_width_m = -1;
  EXPECT_NE(c.validate().find("face_width_m"), std::string::npos);
}

}  // namespace
}  // namespace billetmark::pipeline
