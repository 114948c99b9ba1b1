// Relocalization on rendered 3D frames (Eqs. 4-5 on the twin's depth camera, every sensor effect
// on): the projected flaw start against the truth, with the billet where the roller table puts it.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>

#include "pipeline/face_extraction.hpp"
#include "pipeline/point_cloud.hpp"
#include "pipeline/projection.hpp"
#include "render/renderer.hpp"
#include "scenarios/scenario.hpp"
#include "sim/scene.hpp"
#include "trial.hpp"

namespace billetmark {
namespace {

struct PoseOffset {
  double lateral_m = 0, height_m = 0, roll_deg = 0;
};

/// Across-face error (mm) of the relocalized start of flaws at x2d on `face`, where a vertical
/// tool through the point would land, for the billet offset by `off` from its nominal pose.
std::vector<double> projectionErrors(const app::TrialSpec& spec, sim::BilletFace face, const PoseOffset& off,
                                     const std::vector<double>& x2d_mm, std::uint64_t seed) {
  const hal::SimLineConfig& lc = spec.line;
  render::SceneState s = render::emptyLineScene(lc.layout);
  render::BilletInstance b;
  b.geometry = spec.billet;
  const double y = lc.camera3d.T_world_camera.translation().y();
  const double start = 5.0;  // the flaw's start behind the head, at y_3d = 0
  const Eigen::Isometry3d nominal = render::nominalBilletPose(lc.layout, y + start);
  const Eigen::Vector3d c_w(0.0, y, lc.layout.ridgeZ() - b.geometry.width_m / std::sqrt(2.0));
  Eigen::Isometry3d o = Eigen::Isometry3d::Identity();
  o.translate(Eigen::Vector3d(off.lateral_m, 0.0, off.height_m));
  o.translate(c_w);
  o.rotate(Eigen::AngleAxisd(off.roll_deg * M_PI / 180.0, Eigen::Vector3d::UnitY()));
  o.translate(-c_w);
  b.T_world_billet = o * nominal;
  s.billets.push_back(b);
  const render::DepthCapture cap = render::threadRenderer().render(s, lc.camera3d, seed);
  EXPECT_EQ(cap.error, "");
  const pipeline::PinholeIntrinsics k{cap.intrinsics.fx_px, cap.intrinsics.fy_px, cap.intrinsics.cx_px,
                                      cap.intrinsics.cy_px};
  const pipeline::PointCloud cloud = pipeline::cloudFromZ16(cap.depth_z16, cap.intrinsics.width,
                                                            cap.intrinsics.height, cap.depth_scale_m, k);
  const auto& cc = spec.controller;
  const pipeline::FaceExtractionResult faces =
      pipeline::makeFaceExtractor(cc.face_method, cc.face_extraction)->extract(cloud);
  EXPECT_TRUE(faces.ok()) << faces.message;
  std::vector<double> errs;
  if (!faces.ok()) return errs;
  const pipeline::Face pf = face == sim::BilletFace::kA ? pipeline::Face::kA : pipeline::Face::kB;
  const Eigen::Isometry3d& T_wb = b.T_world_billet;
  const Eigen::Vector3d n = T_wb.linear() * sim::faceNormalStraight(face);
  const Eigen::Vector3d p0 = T_wb * sim::facePointStraight(b.geometry, face, 0.0, start);
  const Eigen::Vector3d u = T_wb.linear() * (sim::facePointStraight(b.geometry, face, 1.0, start) -
                                             sim::facePointStraight(b.geometry, face, 0.0, start));
  for (double x : x2d_mm) {
    const pipeline::ProjectionResult pr =
        pipeline::projectFlawStart(pf == pipeline::Face::kA ? faces.a : faces.b, pf, x * 1e-3, cc.projection);
    EXPECT_TRUE(pr.ok) << pr.message;
    const Eigen::Vector3d p_w = lc.camera3d.T_world_camera * pr.point_cam_m;
    // The vertical through p_w onto the true face.
    const Eigen::Vector3d a(0, 0, -1);
    const Eigen::Vector3d hit = p_w + a * (n.dot(p0 - p_w) / n.dot(a));
    errs.push_back(((hit - p0).dot(u) - x * 1e-3) * 1e3);
  }
  return errs;
}

// Where the roller table seats the billet (a millimetre up or across, a fraction of a degree of
// roll), the flaw start placed by Eq. 5 stays on the flaw: counted from the ridge at the face's
// nominal width, it does not follow the pixel grid's phase on the outer corner. With the paper's
// scale (L' between the edges found), the same poses move it by up to most of a pixel.
TEST(RenderedRelocalization, TheProjectedStartStaysOnTheFlawWhereverTheBilletSits) {
  app::TrialSpec spec =
      app::scenarioTrialSpec(scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml"));
  ASSERT_EQ(spec.controller.projection.scale, pipeline::ProjectionScale::kNominal);
  const std::vector<double> xs{15, 70, 125};
  const std::vector<PoseOffset> poses{PoseOffset{},          PoseOffset{0, 0.0005, 0}, PoseOffset{0, 0.001, 0},
                                      PoseOffset{0, 0.002, 0}, PoseOffset{0, -0.001, 0}, PoseOffset{-0.001, 0, 0},
                                      PoseOffset{0.001, 0, 0}, PoseOffset{0, 0, -0.3},   PoseOffset{0, 0, 0.3}};
  double worst_nominal = 0.0, worst_measured = 0.0;
  for (const PoseOffset& off : poses) {
    for (auto face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
      spec.controller.projection.scale = pipeline::ProjectionScale::kNominal;
      for (double e : projectionErrors(spec, face, off, xs, 1)) worst_nominal = std::max(worst_nominal, std::abs(e));
      spec.controller.projection.scale = pipeline::ProjectionScale::kMeasured;
      for (double e : projectionErrors(spec, face, off, xs, 1)) worst_measured = std::max(worst_measured, std::abs(e));
    }
  }
  std::printf("  worst across-face error over %zu poses: nominal scale %.3f mm, measured scale (Eq. 4) %.3f mm\n",
              poses.size(), worst_nominal, worst_measured);
  EXPECT_LT(worst_nominal, 0.05);
  EXPECT_GT(worst_measured, 3.0 * worst_nominal);
}

// A twisted billet's sections turn along it. One rendered 3D frame (every sensor effect on)
// measures how fast, from its near and far halves, against the turn of the billet's true faces
// between the same two sections; and a straight billet measures no turn.
TEST(RenderedRelocalization, TheSectionsTurnAlongATwistedBilletIsMeasuredInOneFrame) {
  const app::TrialSpec spec =
      app::scenarioTrialSpec(scenarios::loadScenario(std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml"));
  const hal::SimLineConfig& lc = spec.line;
  const double y = lc.camera3d.T_world_camera.translation().y();
  const double start = 5.0;  // the section at y_3d = 0, behind the head
  const Eigen::Isometry3d T_cw = lc.camera3d.T_world_camera.inverse();
  pipeline::FaceExtractionConfig fc = spec.controller.face_extraction;
  fc.crop_y_half_m = spec.controller.refresh_crop_half_m;
  const auto extractor = pipeline::makeFaceExtractor(spec.controller.face_method, fc);
  for (double twist_deg_per_m : {0.0, 0.75, -0.75, 0.3}) {
    render::SceneState s = render::emptyLineScene(lc.layout);
    render::BilletInstance b;
    b.geometry = spec.billet;
    b.geometry.twist_rad_per_m = twist_deg_per_m * M_PI / 180.0;
    b.T_world_billet = render::nominalBilletPose(lc.layout, y + start);
    s.billets.push_back(b);
    const render::DepthCapture cap = render::threadRenderer().render(s, lc.camera3d, 1);
    ASSERT_EQ(cap.error, "");
    const pipeline::PinholeIntrinsics k{cap.intrinsics.fx_px, cap.intrinsics.fy_px, cap.intrinsics.cx_px,
                                        cap.intrinsics.cy_px};
    const pipeline::PointCloud cloud = pipeline::cloudFromZ16(cap.depth_z16, cap.intrinsics.width,
                                                              cap.intrinsics.height, cap.depth_scale_m, k);
    const pipeline::FaceExtractionResult faces = extractor->extract(cloud);
    ASSERT_TRUE(faces.ok()) << faces.message;
    const pipeline::SectionTurnRate rate = pipeline::measureSectionTurnRate(
        cloud, faces, fc.crop_y_half_m, spec.controller.refresh_twist_inlier_m, spec.controller.refresh_twist_min_points);
    ASSERT_TRUE(rate.ok) << rate.message;
    // The truth: the true faces' mean normal, in the camera frame, at two sections 0.1 m apart.
    const Eigen::Vector3d d = faces.pose.ridge_direction;
    auto upAt = [&](double along) {
      Eigen::Vector3d u = Eigen::Vector3d::Zero();
      for (auto face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
        auto p = [&](double across, double a) {
          return T_cw * (b.T_world_billet * sim::deformBilletPoint(b.geometry, sim::facePointStraight(b.geometry, face, across, a)));
        };
        const Eigen::Vector3d o = p(0.07, along);
        Eigen::Vector3d n = (p(0.08, along) - o).cross(p(0.07, along + 0.01) - o).normalized();
        if (n.z() > 0) n = -n;  // toward the camera
        u += n;
      }
      u -= u.dot(d) * d;
      return u.normalized();
    };
    const Eigen::Vector3d u1 = upAt(start + 0.05), u2 = upAt(start - 0.05);  // behind, then ahead
    const double s1 = (T_cw * (b.T_world_billet * Eigen::Vector3d(0, -(start + 0.05), 0))).dot(d);
    const double s2 = (T_cw * (b.T_world_billet * Eigen::Vector3d(0, -(start - 0.05), 0))).dot(d);
    const double truth = std::atan2(d.dot(u1.cross(u2)), u1.dot(u2)) / (s2 - s1);
    std::printf("  twist %+.2f deg/m: measured turn %+.4f deg/m, true %+.4f deg/m (%d points)\n", twist_deg_per_m,
                rate.rad_per_m * 180.0 / M_PI, truth * 180.0 / M_PI, rate.points);
    EXPECT_NEAR(std::abs(truth) * 180.0 / M_PI, std::abs(twist_deg_per_m), 0.01);
    // Over the 1.8 m to the chalk, 0.05 deg/m is 0.09 deg: under 0.1 mm at a face's far edge.
    EXPECT_NEAR(rate.rad_per_m * 180.0 / M_PI, truth * 180.0 / M_PI, 0.05);
  }
}

// Billets with sharp corners and with corners rounded far beyond the nominal 4 mm: the faces are
// found and Eq. 5 places the start on the flaw. Before, a sharp corner's flat strips took the next
// face's normal at their far end, the render blended the shading and the dropouts across the whole
// face, and the face measured 126 mm (refused as occluded); a 15 or 20 mm corner measured 129 or
// 125 mm against a check that expected 140 mm whatever the corner.
TEST(RenderedRelocalization, SharpAndWellRoundedCornersAreFoundAndProjected) {
  const std::string nominal = std::string(BILLETMARK_SCENARIO_DIR) + "/nominal.yaml";
  const std::vector<double> xs{15, 70, 125};
  for (const char* r : {"0", "4", "15", "20"}) {
    SCOPED_TRACE(std::string("billet.corner_radius_mm=") + r);
    const app::TrialSpec spec = app::scenarioTrialSpec(
        scenarios::loadScenario(nominal, {std::string("billet.corner_radius_mm=") + r}));
    double worst = 0.0;
    size_t n = 0;
    for (auto face : {sim::BilletFace::kA, sim::BilletFace::kB}) {
      const std::vector<double> errs = projectionErrors(spec, face, PoseOffset{}, xs, 1);
      n += errs.size();
      for (double e : errs) worst = std::max(worst, std::abs(e));
    }
    std::printf("  corner radius %s mm: worst across-face error %.3f mm\n", r, worst);
    EXPECT_EQ(n, 2 * xs.size());
    EXPECT_LT(worst, 0.15);
  }
}

}  // namespace
}  // namespace billetmark
