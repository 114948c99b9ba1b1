// Scene description, configuration checks, the billet's surface sheet, the line layout.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

#include "render/billet_surface.hpp"
#include "render/depth_camera.hpp"
#include "render/mt_camera.hpp"
#include "render/renderer.hpp"
#include "render/scene_state.hpp"
#include "render_test_support.hpp"

namespace billetmark::render {
namespace {

using ::testing::HasSubstr;

TEST(RenderConfig, DefaultsAreValid) {
  EXPECT_EQ(LineLayout{}.validate(), "");
  EXPECT_EQ(testing::lineScene().validate(), "");
  EXPECT_EQ(defaultMtCamera(sim::BilletFace::kA).validate(), "");
  EXPECT_EQ(defaultMtCamera(sim::BilletFace::kB).validate(), "");
  EXPECT_EQ(defaultDepthCamera().validate(), "");
  EXPECT_EQ(SurfaceAppearance{}.validate(), "");
  EXPECT_EQ(MtSurface{}.validate(), "");
  EXPECT_EQ(WetPatches{}.validate(), "");
}

TEST(RenderConfig, MtMillimetresPerPixelAsDocumented) {
  const MtCameraConfig c = defaultMtCamera(sim::BilletFace::kA);
  EXPECT_EQ(c.intrinsics.width, 1936);
  EXPECT_EQ(c.intrinsics.height, 1216);
  EXPECT_NEAR(mtMillimetresPerPixel(c, 0.40), 0.0938, 1e-4);
  // The face (140 mm) plus margin across the columns.
  EXPECT_GT(c.intrinsics.width * mtMillimetresPerPixel(c, 0.40), 140.0 + 2 * 15.0);
}

TEST(RenderConfig, InvalidMtCameraRefusedByName) {
  MtCameraConfig c = defaultMtCamera(sim::BilletFace::kA);
  c.intrinsics.width = 0;
  c.intrinsics.fx_px = -1.0;
  c.exposure_s = 0.0;
  c.bit_depth = 12;  // with Mono8
  c.vignetting_corner_falloff = 1.5;
  const std::string p = c.validate();
  EXPECT_THAT(p, HasSubstr("intrinsics.width"));
  EXPECT_THAT(p, HasSubstr("intrinsics.fx_px"));
  EXPECT_THAT(p, HasSubstr("exposure_s"));
  EXPECT_THAT(p, HasSubstr("bit_depth"));
  EXPECT_THAT(p, HasSubstr("vignetting_corner_falloff"));
}

TEST(RenderConfig, FoldingDistortionRefused) {
  MtCameraConfig c = defaultMtCamera(sim::BilletFace::kA);
  c.k1 = -8.0;  // r_d(r) turns back before the image corner
  EXPECT_THAT(c.validate(), HasSubstr("k1, k2"));
  c.k1 = 0.0;
  c.T_world_camera.linear() *= 2.0;
  EXPECT_THAT(c.validate(), HasSubstr("T_world_camera"));
}

TEST(RenderConfig, InvalidDepthCameraRefusedByName) {
  DepthCameraConfig c = defaultDepthCamera();
  c.intrinsics.height = 0;
  c.depth_scale_m = 0.0;
  c.max_range_m = 0.1;
  c.dropout_fraction = 2.0;
  c.worker_threads = 0;
  const std::string p = c.validate();
  EXPECT_THAT(p, HasSubstr("intrinsics.height"));
  EXPECT_THAT(p, HasSubstr("depth_scale_m"));
  EXPECT_THAT(p, HasSubstr("max_range_m"));
  EXPECT_THAT(p, HasSubstr("dropout_fraction"));
  EXPECT_THAT(p, HasSubstr("worker_threads"));
}

TEST(RenderConfig, InvalidSceneRefusedByName) {
  SceneState s = testing::lineScene();
  s.billets[0].flaws[1].width_m = 0.0;
  s.billets[0].geometry.corner_radius_m = 0.1;
  s.billets[0].mt.scratch_length_max_m = 0.0;
  s.rollers[2].groove_radius_m = -1.0;
  s.billets[0].chalk[0].points.clear();
  const std::string p = s.validate();
  EXPECT_THAT(p, HasSubstr("billets[0].geometry.corner_radius_m"));
  EXPECT_THAT(p, HasSubstr("billets[0].mt.scratch_length_"));
  EXPECT_THAT(p, HasSubstr("rollers[2].groove_radius_m"));
  EXPECT_THAT(p, HasSubstr("billets[0].chalk[0].points"));
  s = testing::lineScene();
  s.billets[0].flaws[1].width_m = 0.0;
  EXPECT_THAT(s.validate(), HasSubstr("billets[0].flaws[1].width_m"));
}

TEST(RenderConfig, RenderRefusesInvalidInputWithTheReason) {
  Renderer r;
  ASSERT_EQ(r.status(), "") << r.status();
  const SceneState s = testing::lineScene();
  MtCameraConfig c = defaultMtCamera(sim::BilletFace::kA);
  c.intrinsics.height = -3;
  const MtImage img = r.render(s, c, 1);
  EXPECT_THAT(img.error, HasSubstr("intrinsics.height"));
  EXPECT_TRUE(img.mono8.empty());
  DepthCameraConfig d = defaultDepthCamera();
  d.intrinsics.fy_px = 0.0;
  const DepthCapture cap = r.render(s, d, 1);
  EXPECT_THAT(cap.error, HasSubstr("intrinsics.fy_px"));
  EXPECT_TRUE(cap.depth_z16.empty());
}

TEST(RenderConfig, CameraThatSeesNoBilletIsRefused) {
  Renderer r;
  const SceneState s = testing::lineScene();
  // The MT camera turned round, looking away from the billet.
  MtCameraConfig c = defaultMtCamera(sim::BilletFace::kA);
  c.T_world_camera.linear() = c.T_world_camera.linear() * Eigen::AngleAxisd(M_PI, Eigen::Vector3d::UnitX());
  EXPECT_THAT(validateView(s, c), HasSubstr("T_world_camera"));
  EXPECT_THAT(r.render(s, c, 1).error, HasSubstr("sees no part of any billet"));
  // The 3D camera 5 m beyond the billet's head.
  DepthCameraConfig d = defaultDepthCamera();
  d.T_world_camera.translation().y() += 5.0;
  EXPECT_THAT(r.render(s, d, 1).error, HasSubstr("T_world_camera"));
  // No billet at all.
  SceneState empty = s;
  empty.billets.clear();
  EXPECT_THAT(r.render(empty, defaultDepthCamera(), 1).error, HasSubstr("sees no part"));
}

// ---- the surface sheet --------------------------------------------------------------------------

TEST(BilletSurface, FlatPartsMatchFacePointStraight) {
  sim::BilletGeometry g;
  g.corner_radius_m = 0.004;
  for (const sim::BilletFace face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
    for (const double across : {0.01, 0.055, 0.07, 0.13}) {
      Eigen::Vector3d n;
      const Eigen::Vector3d p = straightSurfacePoint(g, perimeterOf(g, face, across), 2.5, &n);
      EXPECT_LT((p - sim::facePointStraight(g, face, across, 2.5)).norm(), 1e-12);
      EXPECT_LT((n - sim::faceNormalStraight(face)).norm(), 1e-12);
    }
  }
  EXPECT_EQ(regionAt(g, perimeterOf(g, sim::BilletFace::kA, 0.07)), SurfaceRegion::kFaceA);
  EXPECT_EQ(regionAt(g, perimeterOf(g, sim::BilletFace::kB, 0.07)), SurfaceRegion::kFaceB);
  EXPECT_EQ(regionAt(g, g.width_m), SurfaceRegion::kCornerRidge);
  EXPECT_EQ(regionAt(g, 0.0), SurfaceRegion::kCornerMinusX);
}

TEST(BilletSurface, CornersAreRoundAndContinuous) {
  sim::BilletGeometry g;
  g.corner_radius_m = 0.004;
  const double L = g.width_m;
  // The ridge arc: every point r from its centre, continuous at the arc's ends.
  const Eigen::Vector3d centre(0.0, -1.0, -g.corner_radius_m * std::sqrt(2.0));
  for (double t = -g.corner_radius_m; t <= g.corner_radius_m; t += 0.0005) {
    const Eigen::Vector3d p = straightSurfacePoint(g, L + t, 1.0);
    EXPECT_NEAR((p - centre).norm(), g.corner_radius_m, 1e-12);
  }
  const double e = 1e-9;
  for (int k = 0; k < 4; ++k) {
    for (const double edge : {k * L - g.corner_radius_m, k * L + g.corner_radius_m}) {
      EXPECT_LT((straightSurfacePoint(g, edge - e, 0.0) - straightSurfacePoint(g, edge + e, 0.0)).norm(), 1e-8);
    }
  }
}

TEST(BilletSurface, SurfaceCoordInvertsTheDeformedSurface) {
  sim::BilletGeometry g;
  g.corner_radius_m = 0.004;
  g.bow_m = 0.01;
  g.twist_rad_per_m = 0.01;
  for (const double p : {-0.1, 0.003, 0.05, 0.139, 0.142, 0.2, 0.279, 0.35}) {
    for (const double a : {0.0, 3.3, 7.0, 13.9}) {
      const Eigen::Vector2d s = surfaceCoordOf(g, surfacePoint(g, p, a));
      EXPECT_NEAR(s.x(), p, 1e-9) << p << " " << a;
      EXPECT_NEAR(s.y(), a, 1e-12);
    }
  }
}

TEST(LineLayoutTest, RollerGroovesCarryTheNominalBillet) {
  const LineLayout line;
  const std::vector<RollerGeometry> rollers = rollerTable(line);
  ASSERT_FALSE(rollers.empty());
  EXPECT_DOUBLE_EQ(rollers.front().y_m, -15.0);
  EXPECT_DOUBLE_EQ(rollers.back().y_m, 27.0);
  EXPECT_EQ(rollers.size(), 22u);
  // A point of the nominal billet's lower +X face above a roller axis lies on the groove wall:
  // its distance to the axis equals groove radius + |x|.
  sim::BilletGeometry g;
  const Eigen::Isometry3d T = nominalBilletPose(line, rollers[7].y_m + 1.0);
  const RollerGeometry& r = rollers[7];
  for (const double from_bottom : {0.02, 0.05, 0.09}) {
    const double h = g.width_m / std::sqrt(2.0);
    const Eigen::Vector3d p_b(from_bottom / std::sqrt(2.0), -1.0, -2.0 * h + from_bottom / std::sqrt(2.0));
    const Eigen::Vector3d p = T * p_b;
    const double radius = std::hypot(p.y() - r.y_m, p.z() - r.z_m);
    EXPECT_NEAR(radius, r.groove_radius_m + std::abs(p.x() - r.centre_x_m), 1e-12);
  }
}

}  // namespace
}  // namespace billetmark::render
