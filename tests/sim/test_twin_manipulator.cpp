// The manipulator and its chalk: trapezoidal moves within the limits, repeatability, faults,
// and the chalk's trace recorded in billet coordinates, with misses and bottoming out.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "sim/billet_surface.hpp"
#include "sim/twin.hpp"
#include "twin_test_support.hpp"

namespace billetmark::sim {
namespace {

using namespace billetmark::sim::testing;

void stepUntilIdle(Twin& twin, double max_s = 10.0) {
  const double t_end = twin.timeS() + max_s;
  while (twin.manipulatorStatus() == ManipulatorStatus::kMoving && twin.timeS() < t_end) twin.step();
  ASSERT_EQ(twin.manipulatorStatus(), ManipulatorStatus::kIdle);
}

TEST(TwinManipulator, MovesStayWithinSpeedAndAccelerationLimits) {
  TwinConfig c;
  c.manipulator.repeatability_sigma_m = 0.0;
  Twin twin(c, 1);
  const ManipulatorConfig& mc = c.manipulator;
  const Eigen::Vector3d target = mc.home_m + Eigen::Vector3d(0.3, 0.2, -0.1);
  EXPECT_EQ(twin.moveTo(target, 10.0), "");  // asks for more than the limit
  EXPECT_EQ(twin.manipulatorStatus(), ManipulatorStatus::kMoving);
  EXPECT_NE(twin.moveTo(target, 0.1).find("busy"), std::string::npos);
  MoveRefusal why = MoveRefusal::kNone;
  twin.moveTo(target, 0.1, &why);
  EXPECT_EQ(why, MoveRefusal::kBusy);
  const double dt = c.physics.time_step_s;
  std::vector<Eigen::Vector3d> tips{mc.home_m};
  while (twin.manipulatorStatus() == ManipulatorStatus::kMoving) {
    twin.step();
    tips.push_back(twin.manipulatorState().tool_tip_m + mc.tool_axis_in_m * mc.pen_lift_m);  // arm (pen up)
  }
  double v_max = 0.0, a_max = 0.0;
  for (std::size_t i = 1; i < tips.size(); ++i) v_max = std::max(v_max, (tips[i] - tips[i - 1]).norm() / dt);
  for (std::size_t i = 1; i + 1 < tips.size(); ++i)
    a_max = std::max(a_max, (tips[i + 1] - 2.0 * tips[i] + tips[i - 1]).norm() / (dt * dt));
  EXPECT_LE(v_max, mc.max_speed_m_s * (1.0 + 1e-9));
  EXPECT_GT(v_max, 0.99 * mc.max_speed_m_s);  // it cruised at the limit
  EXPECT_LE(a_max, mc.max_acceleration_m_s2 * (1.0 + 1e-6));
  // Trapezoid duration: D / v + v / a.
  const double d = (target - mc.home_m).norm();
  const double duration = d / mc.max_speed_m_s + mc.max_speed_m_s / mc.max_acceleration_m_s2;
  EXPECT_NEAR((tips.size() - 1) * dt, duration, 1.5 * dt);
  EXPECT_NEAR((tips.back() - target).norm(), 0.0, 1e-12);
  const ManipulatorState s = twin.manipulatorState();
  EXPECT_NEAR((s.tool_tip_world - mc.T_world_M * s.tool_tip_m).norm(), 0.0, 1e-12);
  // A short move never reaches the speed limit: triangular, peak sqrt(a D).
  EXPECT_EQ(twin.moveTo(target + Eigen::Vector3d(0.0, 0.0, 0.02), 0.5), "");
  std::vector<Eigen::Vector3d> short_tips{tips.back()};
  while (twin.manipulatorStatus() == ManipulatorStatus::kMoving) {
    twin.step();
    short_tips.push_back(twin.manipulatorState().tool_tip_m + mc.tool_axis_in_m * mc.pen_lift_m);
  }
  double v_peak = 0.0;
  for (std::size_t i = 1; i < short_tips.size(); ++i) v_peak = std::max(v_peak, (short_tips[i] - short_tips[i - 1]).norm() / dt);
  EXPECT_NEAR(v_peak, std::sqrt(mc.max_acceleration_m_s2 * 0.02), 0.01);
}

TEST(TwinManipulator, EachMoveLandsOffByTheRepeatabilityError) {
  TwinConfig c;
  c.manipulator.repeatability_sigma_m = 2e-4;
  c.manipulator.max_acceleration_m_s2 = 50.0;
  Twin twin(c, 3);
  const Eigen::Vector3d a = c.manipulator.home_m, b = a + Eigen::Vector3d(0.05, 0.0, -0.05);
  std::vector<Eigen::Vector3d> errors;
  for (int i = 0; i < 400; ++i) {
    const Eigen::Vector3d target = i % 2 ? a : b;
    ASSERT_EQ(twin.moveTo(target, 2.0), "");
    stepUntilIdle(twin);
    const ManipulatorState s = twin.manipulatorState();
    EXPECT_EQ(s.commanded_target_m, target);
    errors.push_back(s.actual_target_m - target);
    EXPECT_NEAR((s.tool_tip_m - c.manipulator.tool_axis_in_m * -c.manipulator.pen_lift_m - s.actual_target_m).norm(), 0.0, 1e-12);
  }
  for (int axis = 0; axis < 3; ++axis) {
    double mean = 0.0, var = 0.0;
    for (const auto& e : errors) mean += e[axis] / errors.size();
    for (const auto& e : errors) var += (e[axis] - mean) * (e[axis] - mean) / (errors.size() - 1);
    EXPECT_NEAR(std::sqrt(var), 2e-4, 0.15 * 2e-4) << axis;
    EXPECT_NEAR(mean, 0.0, 3.0 * 2e-4 / std::sqrt(400.0)) << axis;
  }
}

TEST(TwinManipulator, RefusesBadMovesAndFaultsOutsideItsWorkspace) {
  Twin twin(TwinConfig{}, 1);
  MoveRefusal type = MoveRefusal::kNone;
  EXPECT_NE(twin.moveTo(TwinConfig{}.manipulator.home_m, 0.0, &type), "");
  EXPECT_EQ(type, MoveRefusal::kBadRequest);
  EXPECT_EQ(twin.manipulatorStatus(), ManipulatorStatus::kIdle);
  const std::string why = twin.moveTo(Eigen::Vector3d(0.0, 0.0, 1.0), 0.2, &type);
  EXPECT_NE(why.find("workspace"), std::string::npos) << why;
  EXPECT_EQ(type, MoveRefusal::kOutsideWorkspace);
  EXPECT_EQ(twin.manipulatorStatus(), ManipulatorStatus::kFault);
  EXPECT_NE(twin.manipulatorState().fault.find("workspace"), std::string::npos);
  EXPECT_NE(twin.moveTo(TwinConfig{}.manipulator.home_m, 0.2, &type).find("fault"), std::string::npos);
  EXPECT_EQ(type, MoveRefusal::kFault);
  twin.penDown();
  EXPECT_TRUE(twin.chalkStrokes().empty());  // a faulted arm does not mark
  twin.clearFault();
  EXPECT_EQ(twin.manipulatorStatus(), ManipulatorStatus::kIdle);
  EXPECT_EQ(twin.moveTo(TwinConfig{}.manipulator.home_m + Eigen::Vector3d(0.1, 0, 0), 0.2), "");
  twin.stepFor(0.1);
  twin.stopMotion();
  stepUntilIdle(twin);
  EXPECT_NEAR((twin.manipulatorState().commanded_target_m - twin.manipulatorState().actual_target_m).norm(), 0.0, 1e-15);
}

/// A billet running under the chalk station, and the chalk aimed at face A's width centre where
/// the billet passes the station, `press_m` beyond the surface along the tool axis.
struct MarkingRig {
  TwinConfig config;
  std::unique_ptr<Twin> twin;
  int billet = -1;
  explicit MarkingRig(double press_m, double speed_m_s = 0.2, double length_m = 4.0, double head_m = 13.5) {
    config.line.roller_surface_speed_m_s = speed_m_s;
    twin = std::make_unique<Twin>(config, 5);
    billet = twin->addBillet(billetOfLength(length_m), {}, head_m);  // 9.5..13.5: under the chalk at 11.8
    twin->stepFor(0.05);
    const ManipulatorConfig& mc = config.manipulator;
    const Eigen::Vector3d axis_w = mc.T_world_M.linear() * mc.tool_axis_in_m;
    const double along = twin->billetPose(billet).translation().y() - mc.T_world_M.translation().y();
    const Eigen::Vector3d surface = twin->billetPointWorld(billet, facePointStraight(twin->billetGeometry(billet), BilletFace::kA, 0.07, along));
    const Eigen::Vector3d target_m = mc.T_world_M.inverse() * (surface + axis_w * press_m);
    EXPECT_EQ(twin->moveTo(target_m, 0.5), "");
    stepUntilIdle(*twin);
  }
};

TEST(TwinManipulator, ChalkTraceIsRecordedOnTheBilletInItsOwnCoordinates) {
  MarkingRig rig(0.005);  // 5 mm into the holder's 15 mm travel
  Twin& twin = *rig.twin;
  twin.penDown(7);
  twin.stepFor(1.0);
  const ChalkContact contact = twin.manipulatorState().chalk;
  EXPECT_TRUE(contact.touching);
  EXPECT_NEAR(contact.force_n, rig.config.manipulator.chalk_preload_n + rig.config.manipulator.chalk_stiffness_n_m * contact.compression_m, 1e-9);
  twin.penUp();
  twin.stepFor(0.3);
  ASSERT_EQ(twin.chalkStrokes().size(), 1u);
  const ChalkStrokeRecord& rec = twin.chalkStrokes().front();
  EXPECT_FALSE(rec.open);
  EXPECT_EQ(rec.stroke.flaw_id, 7);
  EXPECT_EQ(rec.billet_id, rig.billet);
  EXPECT_DOUBLE_EQ(rec.stroke.width_m, 0.008);
  EXPECT_EQ(rec.missed_steps, 0);
  EXPECT_EQ(rec.bottomed_out_steps, 0);
  EXPECT_GT(rec.touching_steps, 800);  // down after pen_time_s of the 1 s
  EXPECT_NEAR(rec.max_compression_m, 0.005, 0.0015);
  const BilletGeometry& g = twin.billetGeometry(rig.billet);
  const std::vector<Eigen::Vector3d>& pts = rec.stroke.points;
  ASSERT_GT(pts.size(), 100u);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    EXPECT_NEAR(sectionSignedDistance(g, pts[i]), 0.0, 1e-9);  // on the surface, in B
    EXPECT_NEAR(pts[i].x() * std::sqrt(2.0), 0.07, 0.001);     // face A, across 70 mm
    EXPECT_NEAR(pts[i].z(), -pts[i].x(), 1e-9);
    if (i > 0) {
      EXPECT_LT(pts[i].y(), pts[i - 1].y());  // further behind the head as it runs
    }
    if (i > 0 && i + 1 < pts.size()) {
      EXPECT_GE((pts[i] - pts[i - 1]).norm(), rig.config.manipulator.chalk_point_spacing_m - 1e-12);
    }
  }
  // The trace covers what ran under the chalk while it was down.
  EXPECT_NEAR(pts.front().y() - pts.back().y(), 0.2 * rec.touching_steps * 0.001, 0.002);
}

// After pen up the chalk stays on the surface until the retracting tip has taken up the
// holder's compression: the line ends then (5 mm of a 30 mm, 150 ms lift: 25 ms), not at the
// command. A pen that never touched closes its stroke at once, and pen down for another flaw
// while the chalk is still leaving starts that flaw's own stroke.
TEST(TwinManipulator, AChalkLineEndsWhereTheChalkLeavesTheSurface) {
  MarkingRig rig(0.005);
  Twin& twin = *rig.twin;
  const ManipulatorConfig& mc = rig.config.manipulator;
  twin.penDown(7);
  twin.stepFor(0.5);
  ASSERT_TRUE(twin.manipulatorState().chalk.touching);
  const double compression_m = twin.manipulatorState().chalk.compression_m;
  const double t_up = twin.timeS();
  twin.penUp();
  twin.step();
  ASSERT_EQ(twin.chalkStrokes().size(), 1u);
  EXPECT_TRUE(twin.chalkStrokes().front().open) << "the chalk is still on the surface";
  twin.stepFor(0.3);
  const ChalkStrokeRecord& rec = twin.chalkStrokes().front();
  EXPECT_FALSE(rec.open);
  const double take_up_s = mc.pen_time_s * compression_m / mc.pen_lift_m;
  EXPECT_NEAR(rec.end_time_s - t_up, take_up_s, 0.0021) << "compression " << compression_m;
  EXPECT_GT(rec.end_time_s - t_up, 0.015);
  // The last point lies where the billet was under the chalk as it left: 0.2 m/s on.
  const std::vector<Eigen::Vector3d>& pts = rec.stroke.points;
  ASSERT_GT(pts.size(), 10u);
  EXPECT_NEAR(pts.front().y() - pts.back().y(), 0.2 * rec.touching_steps * 0.001, 0.002);

  MarkingRig short_of(-0.010);  // never touches
  short_of.twin->penDown(3);
  short_of.twin->stepFor(0.5);
  short_of.twin->penUp();
  short_of.twin->step();
  ASSERT_EQ(short_of.twin->chalkStrokes().size(), 1u);
  EXPECT_FALSE(short_of.twin->chalkStrokes().front().open);

  MarkingRig again(0.005);
  again.twin->penDown(1);
  again.twin->stepFor(0.5);
  again.twin->penUp();
  again.twin->step();
  again.twin->penDown(2);
  again.twin->stepFor(0.5);
  ASSERT_EQ(again.twin->chalkStrokes().size(), 2u);
  EXPECT_FALSE(again.twin->chalkStrokes()[0].open);
  EXPECT_EQ(again.twin->chalkStrokes()[1].stroke.flaw_id, 2);
  EXPECT_TRUE(again.twin->chalkStrokes()[1].open);
}

TEST(TwinManipulator, AFastLinesChalkTraceHasNoGaps) {
  // At 2 m/s a 1 ms step moves the billet 2 mm under the chalk: the line drawn between two
  // steps' contacts is in the trace too, so the metrics see the mark the chalk made.
  MarkingRig rig(0.005, 2.0, 8.0, 14.5);
  Twin& twin = *rig.twin;
  twin.penDown(9);
  twin.stepFor(0.4);
  twin.penUp();
  twin.stepFor(0.3);
  ASSERT_EQ(twin.chalkStrokes().size(), 1u);
  const ChalkStrokeRecord& rec = twin.chalkStrokes().front();
  EXPECT_EQ(rec.missed_steps, 0);
  const std::vector<Eigen::Vector3d>& pts = rec.stroke.points;
  ASSERT_GT(pts.size(), 100u);
  const double spacing = rig.config.manipulator.chalk_point_spacing_m;
  const BilletGeometry& g = twin.billetGeometry(rig.billet);
  double max_gap = 0.0;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    EXPECT_NEAR(sectionSignedDistance(g, pts[i]), 0.0, 1e-6);  // between contacts on a flat face
    EXPECT_NEAR(pts[i].x() * std::sqrt(2.0), 0.07, 0.001);
    if (i > 0) max_gap = std::max(max_gap, (pts[i] - pts[i - 1]).norm());
  }
  EXPECT_LE(max_gap, spacing + 1e-9);
  // The case it is about: the billet ran more than twice the spacing per step under the chalk.
  const double per_step = (pts.front().y() - pts.back().y()) / rec.touching_steps;
  EXPECT_GT(per_step, 2.0 * spacing) << per_step;
}

TEST(TwinManipulator, ChalkOutOfReachIsRecordedAsMissed) {
  MarkingRig rig(-0.010);  // the free tip stops 10 mm short of the surface
  Twin& twin = *rig.twin;
  twin.penDown(3);
  twin.stepFor(0.5);
  EXPECT_FALSE(twin.manipulatorState().chalk.touching);
  EXPECT_NEAR(twin.manipulatorState().chalk.gap_m, 0.010, 0.001);
  twin.penUp();
  ASSERT_EQ(twin.chalkStrokes().size(), 1u);
  const ChalkStrokeRecord& rec = twin.chalkStrokes().front();
  EXPECT_TRUE(rec.stroke.points.empty());
  EXPECT_EQ(rec.touching_steps, 0);
  EXPECT_GT(rec.missed_steps, 300);
}

TEST(TwinManipulator, ChalkPressedBeyondItsTravelIsRecordedAsBottomedOut) {
  MarkingRig rig(0.025);  // 25 mm: 10 mm beyond the holder's travel
  Twin& twin = *rig.twin;
  twin.penDown();
  twin.stepFor(0.5);
  EXPECT_TRUE(twin.manipulatorState().chalk.bottomed_out);
  twin.penUp();
  const ChalkStrokeRecord& rec = twin.chalkStrokes().front();
  EXPECT_GT(rec.bottomed_out_steps, 300);
  EXPECT_GT(rec.max_compression_m, rig.config.manipulator.chalk_travel_m);
  EXPECT_FALSE(rec.stroke.points.empty());  // it still marks
}

}  // namespace
}  // namespace billetmark::sim
