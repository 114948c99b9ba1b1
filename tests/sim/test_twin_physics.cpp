// The billet on the rollers: seat height, friction drive, straight running without
// perturbations, several billets, bent billets, determinism.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "sim/billet_surface.hpp"
#include "sim/twin.hpp"
#include "twin_test_support.hpp"

namespace billetmark::sim {
namespace {

using namespace billetmark::sim::testing;

/// Seat height, predicted from the geometry: the lower faces lie on the 45 degree walls, so the
/// (virtual, sharp) ridge is sqrt 2 L above the grooves' apex, less the contacts' compliance
/// under the weight (each roller: two walls of two points of stiffness k, 2k vertically).
double predictedRidgeZ(const TwinConfig& c, const BilletGeometry& g, int rollers_under) {
  const double weight = billetMassProperties(g).mass_kg * c.physics.gravity_m_s2;
  const double sag = weight / (2.0 * c.physics.contact_stiffness_n_m * rollers_under);
  return nominalRidgeZ(c, g) - sag;
}

TEST(TwinPhysics, SettlesInTheGrooveAtThePredictedHeight) {
  for (double corner : {0.002, 0.004, 0.010}) {
    TwinConfig c;
    c.line.roller_surface_speed_m_s = 0.0;  // at rest
    c.physics.initial_clearance_m = 0.002;  // dropped 2 mm
    Twin twin(c, 1);
    BilletGeometry g = billetOfLength(5.0);
    g.corner_radius_m = corner;
    const int id = twin.addBillet(g, {}, 4.5);  // over the rollers at 1 and 3 (and under its CoM)
    twin.stepFor(0.5);
    const Eigen::Isometry3d T = twin.billetPose(id);
    EXPECT_NEAR(T.translation().z(), predictedRidgeZ(c, g, 2), 0.5e-3) << corner;
    EXPECT_NEAR(T.translation().z(), predictedRidgeZ(c, g, 2), 0.02e-3) << corner;  // in fact
    // Centred and level to the solver's convergence (10 iterations leave a few micrometres).
    EXPECT_NEAR(T.translation().x(), 0.0, 1e-5);
    EXPECT_NEAR(angles(T).roll_rad, 0.0, 1e-4);
    EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.norm(), 0.0, 1e-4);
  }
}

// The line stopping and starting again (the calibration procedure brings its billet into place
// this way): the billet stops with the rollers, stays, and goes on at the new speed; a roller's
// out-of-round turn keeps its phase across the stop.
TEST(TwinPhysics, StoppingTheRollersStopsTheBilletAndStartingThemCarriesItOn) {
  TwinConfig c;
  c.line.roller_surface_speed_m_s = 0.2;
  c.perturbations.roller_eccentricity_sigma_m = 0.0002;
  Twin twin(c, 1);
  const int id = twin.addBillet(billetOfLength(6.0), {}, 2.0);
  twin.stepFor(1.0);
  EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.y(), 0.2, 0.002);
  EXPECT_DOUBLE_EQ(twin.rollerSurfaceSpeed(), 0.2);
  const double z_before = twin.rollerGroovePose(2).translation().z();
  twin.setRollerSurfaceSpeed(0.0);
  // The groove does not jump when the speed changes.
  EXPECT_DOUBLE_EQ(twin.rollerGroovePose(2).translation().z(), z_before);
  twin.stepFor(1.0);
  EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.norm(), 0.0, 1e-3);
  const double stopped_at = twin.billetTravel(id);
  const Eigen::Vector3d groove_stopped = twin.rollerGroovePose(2).translation();
  twin.stepFor(2.0);
  EXPECT_NEAR(twin.billetTravel(id), stopped_at, 1e-4) << "stays where it stopped";
  EXPECT_NEAR((twin.rollerGroovePose(2).translation() - groove_stopped).norm(), 0.0, 1e-12) << "rollers at rest";
  twin.setRollerSurfaceSpeed(0.4);
  twin.stepFor(1.0);
  EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.y(), 0.4, 0.004);
  EXPECT_THROW(twin.setRollerSurfaceSpeed(-0.1), std::invalid_argument);
  EXPECT_THROW(twin.setRollerSurfaceSpeed(std::nan("")), std::invalid_argument);
}

TEST(TwinPhysics, FrictionFromTheRollersDrivesTheBilletAtTheirSurfaceSpeed) {
  for (double speed : {0.2, 0.5}) {
    TwinConfig c;
    c.line.roller_surface_speed_m_s = speed;
    c.physics.billet_starts_at_line_speed = false;  // placed at rest: only friction can move it
    Twin twin(c, 1);
    const int id = twin.addBillet(billetOfLength(6.0), {}, 2.0);
    twin.stepFor(0.5);
    // Friction accelerated it (at most mu sqrt 2 g) and it now rolls with the rollers.
    EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.y(), speed, 0.01 * speed);
    const double y0 = twin.billetTravel(id), t0 = twin.timeS();
    twin.stepFor(2.0 / speed);  // 2 m
    const double mean_speed = (twin.billetTravel(id) - y0) / (twin.timeS() - t0);
    EXPECT_NEAR(mean_speed, speed, 0.01 * speed) << speed;
    EXPECT_NEAR(mean_speed, speed, 1e-4 * speed) << speed;  // no slip is modelled at the rollers
  }
  // Without friction the rollers cannot move it.
  TwinConfig c;
  c.physics.friction = 0.0;
  c.physics.billet_starts_at_line_speed = false;
  Twin twin(c, 1);
  const int id = twin.addBillet(billetOfLength(6.0), {}, 2.0);
  twin.stepFor(1.0);
  EXPECT_NEAR(twin.billetTravel(id), 0.0, 1e-6);
}

TEST(TwinPhysics, FrictionLimitsTheAcceleration) {
  TwinConfig c;
  c.physics.billet_starts_at_line_speed = false;
  c.physics.friction = 0.1;
  c.line.roller_surface_speed_m_s = 1.0;
  Twin twin(c, 1);
  const int id = twin.addBillet(billetOfLength(6.0), {}, 2.0);
  twin.stepFor(0.05);
  const double v0 = twin.billetVelocity(id).linear_m_s.y();
  twin.stepFor(0.1);
  // Walls at 45 degrees: the normal forces add up to sqrt 2 m g, friction to mu sqrt 2 m g.
  const double accel = (twin.billetVelocity(id).linear_m_s.y() - v0) / 0.1;
  EXPECT_NEAR(accel, 0.1 * std::sqrt(2.0) * 9.81, 0.05 * 0.1 * std::sqrt(2.0) * 9.81);
}

TEST(TwinPhysics, RunsStraightOverEightMetresWithoutPerturbations) {
  TwinConfig c;  // perturbations off by default
  Twin twin(c, 3);
  const BilletGeometry g = billetOfLength(14.0);
  const int id = twin.addBillet(g, {}, 0.0);
  twin.stepFor(0.2);
  double max_roll = 0.0, max_yaw = 0.0, max_lateral = 0.0, min_z = 1e9, max_z = -1e9;
  while (twin.billetTravel(id) < 8.0) {
    twin.stepFor(0.01);
    const Eigen::Isometry3d T = twin.billetPose(id);
    const PoseAngles a = angles(T);
    max_roll = std::max(max_roll, std::abs(a.roll_rad));
    max_yaw = std::max(max_yaw, std::abs(a.yaw_rad));
    for (double along : {0.0, g.length_m}) {
      const Eigen::Vector3d p = T * Eigen::Vector3d(0.0, -along, 0.0);
      max_lateral = std::max(max_lateral, std::abs(p.x()));
      min_z = std::min(min_z, p.z());
      max_z = std::max(max_z, p.z());
    }
  }
  EXPECT_LT(max_roll, deg(0.01));
  EXPECT_LT(max_yaw, deg(0.01));
  EXPECT_LT(max_lateral, 0.1e-3);
  EXPECT_LT(max_z - min_z, 0.1e-3);
  EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.y(), 0.2, 1e-4);
}

TEST(TwinPhysics, SeveralBilletsBackToBack) {
  Twin twin(TwinConfig{}, 1);
  const BilletGeometry g = billetOfLength(6.0);
  const int a = twin.addBillet(g, {}, 6.0);
  const int b = twin.addBillet(g, {}, -0.3);  // 0.3 m gap behind the first
  const int c = twin.addBillet(g, {}, -6.3);  // touching the second's tail
  EXPECT_EQ(a, 0);
  EXPECT_EQ(b, 1);
  EXPECT_EQ(c, 2);
  EXPECT_EQ(twin.billetCount(), 3);
  twin.stepFor(10.0);
  for (int id : {a, b, c}) {
    EXPECT_NEAR(twin.billetTravel(id), 2.0, 0.01) << id;
    const Eigen::Isometry3d T = twin.billetPose(id);
    EXPECT_NEAR(T.translation().z(), nominalRidgeZ(twin.config(), g), 0.1e-3) << id;
    EXPECT_NEAR(T.translation().x(), 0.0, 0.1e-3) << id;
  }
  const double gap_ab = twin.billetPose(a).translation().y() - g.length_m - twin.billetPose(b).translation().y();
  const double gap_bc = twin.billetPose(b).translation().y() - g.length_m - twin.billetPose(c).translation().y();
  EXPECT_NEAR(gap_ab, 0.3, 1e-3);
  EXPECT_NEAR(gap_bc, 0.0, 1e-3);  // in contact, not inside each other
}

TEST(TwinPhysics, ARetiredBilletIsCarriedOnAsItLiesAndTheOthersDoNotFeelIt) {
  // Two twins of the same two billets; in the second the first billet is retired after 2 s.
  // It then moves along +Y at the rollers' surface speed and nothing else; the billet behind
  // runs as in the first twin. Not bit for bit: Bullet orders and ends the sequential-impulse
  // iterations over every contact in the world together, so the billet differs by the
  // solver's noise (micrometres), not by anything the retired billet did to it.
  Twin kept(TwinConfig{}, 1), retired(TwinConfig{}, 1);
  const BilletGeometry g = billetOfLength(6.0);
  for (Twin* t : {&kept, &retired}) {
    t->addBillet(g, {}, 6.0);
    t->addBillet(g, {}, -0.3);
    t->stepFor(2.0);
  }
  retired.retireBillet(0);
  EXPECT_TRUE(retired.billetRetired(0));
  EXPECT_FALSE(retired.billetRetired(1));
  const Eigen::Isometry3d at_retire = retired.billetPose(0);
  const double t0 = retired.timeS();
  kept.stepFor(3.0);
  retired.stepFor(3.0);
  const Eigen::Isometry3d later = retired.billetPose(0);
  const double v = retired.rollerSurfaceSpeed();
  EXPECT_NEAR(later.translation().y() - at_retire.translation().y(), v * (retired.timeS() - t0), 1e-9);
  EXPECT_EQ(later.translation().x(), at_retire.translation().x());
  EXPECT_EQ(later.translation().z(), at_retire.translation().z());
  EXPECT_TRUE(later.linear().isApprox(at_retire.linear(), 1e-12));
  EXPECT_EQ(retired.billetVelocity(0).linear_m_s.y(), v);
  const Eigen::Isometry3d a = kept.billetPose(1), b = retired.billetPose(1);
  EXPECT_NEAR(a.translation().x(), b.translation().x(), 20e-6);
  EXPECT_NEAR(a.translation().y(), b.translation().y(), 20e-6);
  EXPECT_NEAR(a.translation().z(), b.translation().z(), 20e-6);
  EXPECT_EQ(retired.physicsFault(), "");
}

TEST(TwinPhysics, BentAndTwistedBilletRidesOnItsOwnSurface) {
  Twin twin(TwinConfig{}, 1);
  BilletGeometry g = billetOfLength(8.0);
  g.bow_m = 0.006;
  g.twist_rad_per_m = deg(0.5);
  FlawLine f;
  f.start_m = 2.0;
  const int id = twin.addBillet(g, {f}, 0.0);
  twin.stepFor(5.0);
  EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.y(), 0.2, 0.002);
  // Where each roller carries it, the billet's deformed section sits in that groove: the
  // centre axis over the roller is at the apex + L / sqrt 2 and on the centre line (within the
  // contact compliance and what the other sections' fit leaves).
  const Eigen::Isometry3d T = twin.billetPose(id);
  int checked = 0;
  for (const RollerTruth& r : twin.rollers()) {
    const double along = T.translation().y() - r.y_m;
    if (along < 0.5 || along > g.length_m - 0.5) continue;
    const Eigen::Vector3d axis_b = sectionMap(g, along).toDeformed(centreAxisOffset(g) + Eigen::Vector3d(0, -along, 0));
    const Eigen::Vector3d axis_w = T * axis_b;
    EXPECT_LT(std::abs(axis_w.z() - (twin.config().line.pass_line_z_m + g.width_m / std::sqrt(2.0))), 3e-3);
    ++checked;
  }
  EXPECT_GE(checked, 3);
  // The flaw line in the world lies on the billet's deformed surface.
  const std::vector<FlawLineWorld> lines = twin.flawLinesWorld(id);
  ASSERT_EQ(lines.size(), 1u);
  const Eigen::Vector3d start_b = T.inverse() * lines[0].start_world;
  EXPECT_NEAR((start_b - deformBilletPoint(g, facePointStraight(g, f.face, f.across_m, f.start_m))).norm(), 0.0, 1e-9);
}

TEST(TwinPhysics, ABilletBowedWithinMillTolerancesSettlesIntoTheGrooves) {
  // 15 mm over 14 m (about 1 mm/m; mills allow several mm per metre). Seated on the chord, the
  // middle sections started 10 mm into a groove's wall and the billet fell through the table.
  Twin twin(TwinConfig{}, 1);
  BilletGeometry g = billetOfLength(14.0);
  g.bow_m = 0.015;
  const int id = twin.addBillet(g, {}, 6.0);
  twin.stepFor(5.0);
  EXPECT_EQ(twin.physicsFault(), "");
  EXPECT_NEAR(twin.billetVelocity(id).linear_m_s.y(), 0.2, 0.005);
  const Eigen::Isometry3d T = twin.billetPose(id);
  EXPECT_LT(std::abs(T.translation().x()), g.bow_m);
  EXPECT_NEAR(T.translation().z(), nominalRidgeZ(twin.config(), g), 0.01);
}

/// How a 20 mm bowed billet's head comes over the roller at 7 m: its fastest rise and its
/// highest lift above its seat.
struct HeadOverRoller {
  std::string fault;
  int rollers_met = 0;
  double peak_up_m_s = 0.0, peak_rise_m = 0.0;
};
HeadOverRoller bowedHeadOverARoller(double lead_in_m) {
  TwinConfig c;
  c.physics.roller_lead_in_m = lead_in_m;
  Twin twin(c, 1);
  BilletGeometry g = billetOfLength(14.0);
  g.bow_m = 0.02;
  const int id = twin.addBillet(g, {}, 6.3);  // the head 0.7 m short of the roller at 7
  twin.stepFor(1.0);                          // seated
  const double dt = twin.config().physics.time_step_s;
  const double seat_z = nominalRidgeZ(twin.config(), g);
  const double head0 = twin.billetPose(id).translation().y();
  double z_last = twin.billetPose(id).translation().z();
  HeadOverRoller out;
  const int steps = static_cast<int>(std::lround(10.0 / dt));  // 2 m: over the roller at 7
  for (int i = 0; i < steps && twin.physicsFault().empty(); ++i) {
    twin.step();
    const double z = twin.billetPose(id).translation().z();
    out.peak_up_m_s = std::max(out.peak_up_m_s, (z - z_last) / dt);
    out.peak_rise_m = std::max(out.peak_rise_m, z - seat_z);
    z_last = z;
  }
  const double head1 = twin.billetPose(id).translation().y();
  for (const RollerTruth& r : twin.rollers()) out.rollers_met += r.y_m > head0 && r.y_m <= head1;
  out.fault = twin.physicsFault();
  return out;
}

TEST(TwinPhysics, ABowedBilletsHeadRidesUpOntoTheRollersItMeetsOffCentre) {
  // A 20 mm bow leaves the head well off the grooves' centre line, so it meets each roller
  // pressed into one wall. It must ride up that wall over the roller's lead-in. Met on the
  // contact line alone (lead-in 0), the head arrives there already millimetres into the wall,
  // and the contact's spring throws the billet up (in the nominal scenario's first trial at this
  // bow, 110 mm up and across, which the 2D cameras saw as false flaws).
  const HeadOverRoller with = bowedHeadOverARoller(TwinConfig{}.physics.roller_lead_in_m);
  EXPECT_EQ(with.fault, "");
  EXPECT_EQ(with.rollers_met, 1);
  // Riding up over the lead-in: some 9 mm in a quarter of a second (33 mm/s at the most).
  EXPECT_LT(with.peak_up_m_s, 0.1);
  EXPECT_LT(with.peak_rise_m, 0.02);
  // On the contact line alone: thrown (1.26 m/s, and 66 mm above the seat).
  const HeadOverRoller without = bowedHeadOverARoller(0.0);
  EXPECT_EQ(without.fault, "");  // thrown, but back in its grooves
  EXPECT_EQ(without.rollers_met, 1);
  EXPECT_GT(without.peak_up_m_s, 0.5);
  EXPECT_GT(without.peak_rise_m, 0.04);
}

TEST(TwinPhysics, ABilletThrownOffTheTableIsAPhysicsFault) {
  TwinConfig c;
  c.perturbations.push_force_sigma_n = Eigen::Vector3d(2e5, 0.0, 0.0);  // far beyond any brush
  Twin twin(c, 3);
  twin.addBillet(billetOfLength(8.0), {}, 8.0);
  EXPECT_EQ(twin.physicsFault(), "");
  for (int i = 0; i < 200 && twin.physicsFault().empty(); ++i) twin.stepFor(0.05);
  EXPECT_NE(twin.physicsFault().find("billet 0 left the roller table"), std::string::npos) << twin.physicsFault();
}

/// Pose trajectory of a perturbed run, as raw bytes.
std::vector<double> trajectory(std::uint64_t seed) {
  TwinConfig c;
  c.perturbations.roller_height_sigma_m = 0.0005;
  c.perturbations.roller_lateral_sigma_m = 0.0005;
  c.perturbations.roller_eccentricity_sigma_m = 0.0002;
  c.perturbations.groove_asymmetry_sigma_rad = deg(0.3);
  c.perturbations.push_force_sigma_n = Eigen::Vector3d(300.0, 100.0, 300.0);
  c.perturbations.push_torque_sigma_nm = Eigen::Vector3d(50.0, 50.0, 50.0);
  Twin twin(c, seed);
  twin.addBillet(billetOfLength(6.0), {}, 4.0);
  twin.addBillet(billetOfLength(5.0), {}, -2.1);
  std::vector<double> out;
  for (int i = 0; i < 3000; ++i) {
    twin.step();
    for (int id = 0; id < 2; ++id) {
      const Eigen::Matrix4d m = twin.billetPose(id).matrix();
      out.insert(out.end(), m.data(), m.data() + 16);
    }
  }
  return out;
}

TEST(TwinPhysics, SameSeedGivesABitIdenticalTrajectory) {
  const std::vector<double> a = trajectory(11), b = trajectory(11), other = trajectory(12);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(std::memcmp(a.data(), b.data(), a.size() * sizeof(double)), 0);
  EXPECT_NE(std::memcmp(a.data(), other.data(), a.size() * sizeof(double)), 0);
}

}  // namespace
}  // namespace billetmark::sim
