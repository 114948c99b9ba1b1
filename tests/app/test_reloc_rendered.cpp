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

}  // namespace
}  // namespace billetmark
