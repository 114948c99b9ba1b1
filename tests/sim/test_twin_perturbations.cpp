// The perturbations f(v): each realisation follows its parameters, the billet follows the
// realised rollers, pushes move it by force over contact stiffness, and more of any of them
// changes the billet's pose more between the detection station and the 3D camera.
#include <gtest/gtest.h>

#include <cmath>
#include <numeric>
#include <tuple>
#include <vector>

#include "sim/billet_surface.hpp"
#include "sim/twin.hpp"
#include "twin_test_support.hpp"

namespace billetmark::sim {
namespace {

using namespace billetmark::sim::testing;

struct Moments {
  double mean = 0.0, sd = 0.0, rms = 0.0;
};
Moments moments(const std::vector<double>& x) {
  Moments m;
  const double n = static_cast<double>(x.size());
  for (double v : x) m.mean += v / n;
  for (double v : x) {
    m.sd += (v - m.mean) * (v - m.mean) / (n - 1.0);
    m.rms += v * v / n;
  }
  m.sd = std::sqrt(m.sd);
  m.rms = std::sqrt(m.rms);
  return m;
}

TEST(TwinPerturbations, RollerRealisationsFollowTheirSigmas) {
  TwinConfig c;
  c.perturbations.roller_height_sigma_m = 0.0005;
  c.perturbations.roller_lateral_sigma_m = 0.0003;
  c.perturbations.roller_eccentricity_sigma_m = 0.0002;
  c.perturbations.groove_asymmetry_sigma_rad = deg(0.2);
  std::vector<double> h, l, e, a, cos_phase, sin_phase;
  for (std::uint64_t seed = 1; seed <= 40; ++seed) {
    const Twin twin(c, seed);
    for (const RollerTruth& r : twin.rollers()) {
      h.push_back(r.height_offset_m);
      l.push_back(r.lateral_offset_m);
      e.push_back(r.eccentricity_m);
      a.push_back(r.groove_asymmetry_rad);
      EXPECT_GE(r.eccentricity_m, 0.0);
      EXPECT_GE(r.eccentricity_phase_rad, 0.0);
      EXPECT_LT(r.eccentricity_phase_rad, 2.0 * kPi);
      cos_phase.push_back(std::cos(r.eccentricity_phase_rad));
      sin_phase.push_back(std::sin(r.eccentricity_phase_rad));
    }
  }
  const double n = static_cast<double>(h.size());
  ASSERT_GE(n, 800);
  // Standard error of a sample sigma: sigma / sqrt(2 n), 2.5 % here; allow 3 of them.
  const struct {
    const char* name;
    const std::vector<double>& x;
    double sigma;
  } gaussians[] = {{"height", h, 0.0005}, {"lateral", l, 0.0003}, {"asymmetry", a, deg(0.2)}};
  for (const auto& g : gaussians) {
    const Moments m = moments(g.x);
    EXPECT_NEAR(m.sd, g.sigma, 0.075 * g.sigma) << g.name;
    EXPECT_NEAR(m.mean, 0.0, 3.0 * g.sigma / std::sqrt(n)) << g.name;
  }
  EXPECT_NEAR(moments(e).rms, 0.0002, 0.075 * 0.0002);  // half-normal with that RMS
  EXPECT_NEAR(moments(cos_phase).mean, 0.0, 0.1);       // phases uniform
  EXPECT_NEAR(moments(sin_phase).mean, 0.0, 0.1);
  // Independent draws: no correlation between height and lateral.
  double r = 0.0;
  const Moments mh = moments(h), ml = moments(l);
  for (std::size_t i = 0; i < h.size(); ++i) r += (h[i] - mh.mean) * (l[i] - ml.mean) / ((n - 1.0) * mh.sd * ml.sd);
  EXPECT_LT(std::abs(r), 0.1);
}

TEST(TwinPerturbations, OffIsZeroAndEachHasItsOwnStream) {
  const Twin off(TwinConfig{}, 5);
  for (const RollerTruth& r : off.rollers()) {
    EXPECT_EQ(r.height_offset_m, 0.0);
    EXPECT_EQ(r.lateral_offset_m, 0.0);
    EXPECT_EQ(r.eccentricity_m, 0.0);
    EXPECT_EQ(r.groove_asymmetry_rad, 0.0);
  }
  TwinConfig all;
  all.perturbations.roller_height_sigma_m = 0.001;
  all.perturbations.roller_lateral_sigma_m = 0.001;
  all.perturbations.groove_asymmetry_sigma_rad = 0.001;
  TwinConfig heights_only;
  heights_only.perturbations.roller_height_sigma_m = 0.001;
  const Twin a(all, 5), b(heights_only, 5);
  for (std::size_t k = 0; k < a.rollers().size(); ++k) {
    EXPECT_EQ(a.rollers()[k].height_offset_m, b.rollers()[k].height_offset_m);
    EXPECT_EQ(b.rollers()[k].lateral_offset_m, 0.0);
  }
}

// One site, one roller table: twins of different seeds that carry the same installation seed
// have the same rollers (height, lateral, out-of-round amplitude, groove asymmetry), each with
// its own eccentricity phase; without it every seed is its own roller table.
TEST(TwinPerturbations, AnInstallationSeedFixesTheRollerTableAcrossTwins) {
  TwinConfig c;
  c.perturbations.roller_height_sigma_m = 0.0005;
  c.perturbations.roller_lateral_sigma_m = 0.0005;
  c.perturbations.roller_eccentricity_sigma_m = 0.0002;
  c.perturbations.groove_asymmetry_sigma_rad = 0.003;
  const Twin own5(c, 5), own6(c, 6);
  c.perturbations.installation_seed = 77;
  const Twin site5(c, 5), site6(c, 6);
  ASSERT_EQ(site5.rollers().size(), site6.rollers().size());
  ASSERT_GE(site5.rollers().size(), 3u);
  int phases_differ = 0, own_differ = 0;
  for (std::size_t k = 0; k < site5.rollers().size(); ++k) {
    const RollerTruth& a = site5.rollers()[k];
    const RollerTruth& b = site6.rollers()[k];
    EXPECT_EQ(a.height_offset_m, b.height_offset_m);
    EXPECT_EQ(a.lateral_offset_m, b.lateral_offset_m);
    EXPECT_EQ(a.eccentricity_m, b.eccentricity_m);
    EXPECT_EQ(a.groove_asymmetry_rad, b.groove_asymmetry_rad);
    phases_differ += a.eccentricity_phase_rad != b.eccentricity_phase_rad;
    // The phase is the twin's own: the same as without the installation seed.
    EXPECT_EQ(a.eccentricity_phase_rad, own5.rollers()[k].eccentricity_phase_rad);
    own_differ += own5.rollers()[k].height_offset_m != own6.rollers()[k].height_offset_m;
  }
  EXPECT_EQ(phases_differ, static_cast<int>(site5.rollers().size()));
  EXPECT_EQ(own_differ, static_cast<int>(site5.rollers().size()));
}

TEST(TwinPerturbations, GroovesMoveWithTheirEccentricity) {
  TwinConfig c;
  c.perturbations.roller_eccentricity_sigma_m = 0.0003;
  c.perturbations.roller_height_sigma_m = 0.0005;
  c.perturbations.roller_lateral_sigma_m = 0.0005;
  c.perturbations.groove_asymmetry_sigma_rad = deg(0.5);
  Twin twin(c, 9);
  twin.stepFor(1.234);
  const double w = c.line.roller_surface_speed_m_s / c.line.roller_contact_radius_m;
  for (const RollerTruth& r : twin.rollers()) {
    const Eigen::Isometry3d G = twin.rollerGroovePose(r.index);
    const double bob = r.eccentricity_m * std::cos(w * twin.timeS() + r.eccentricity_phase_rad);
    EXPECT_NEAR(G.translation().z(), r.height_offset_m + bob, 1e-15);
    EXPECT_NEAR(G.translation().x(), r.lateral_offset_m, 1e-15);
    EXPECT_NEAR(G.translation().y(), r.y_m, 1e-15);
    // The +X wall is steeper by half the asymmetry, the -X wall shallower by as much.
    const Eigen::Vector3d plus_wall = G.linear() * Eigen::Vector3d(1.0, 0.0, 1.0).normalized();
    const Eigen::Vector3d minus_wall = G.linear() * Eigen::Vector3d(-1.0, 0.0, 1.0).normalized();
    const double plus_angle = std::atan2(plus_wall.z(), plus_wall.x());
    const double minus_angle = std::atan2(minus_wall.z(), -minus_wall.x());
    EXPECT_NEAR(plus_angle - minus_angle, r.groove_asymmetry_rad, 1e-12);
    EXPECT_NEAR(plus_angle + minus_angle, kPi / 2, 1e-12);  // still a 90 degree V
  }
}

TEST(TwinPerturbations, BilletSitsInTheRealisedGrooves) {
  TwinConfig c;
  c.line.roller_surface_speed_m_s = 0.0;
  c.perturbations.roller_height_sigma_m = 0.001;
  c.perturbations.roller_lateral_sigma_m = 0.001;
  c.perturbations.groove_asymmetry_sigma_rad = deg(0.3);
  for (std::uint64_t seed : {1, 2, 3}) {
    Twin twin(c, seed);
    const BilletGeometry g = billetOfLength(3.0);
    const int id = twin.addBillet(g, {}, 3.5);  // on the rollers at 1 and 3, its CoM at 2
    twin.stepFor(0.5);
    const Eigen::Isometry3d T = twin.billetPose(id);
    const RollerTruth& r1 = twin.rollers()[8];
    const RollerTruth& r3 = twin.rollers()[9];
    ASSERT_DOUBLE_EQ(r1.y_m, 1.0);
    ASSERT_DOUBLE_EQ(r3.y_m, 3.0);
    // The V turned by -asymmetry / 2 about its apex rolls the billet by as much; two rollers
    // that disagree leave a rigid billet in between.
    const double roll = angles(T).roll_rad;
    const double lo = std::min(-0.5 * r1.groove_asymmetry_rad, -0.5 * r3.groove_asymmetry_rad);
    const double hi = std::max(-0.5 * r1.groove_asymmetry_rad, -0.5 * r3.groove_asymmetry_rad);
    EXPECT_GE(roll, lo - deg(0.01)) << seed;
    EXPECT_LE(roll, hi + deg(0.01)) << seed;
    // Over each roller the centre axis sits on that groove's axis (apex + L / sqrt 2 along the
    // turned V's bisector).
    for (const RollerTruth& r : {r1, r3}) {
      const double along = T.translation().y() - r.y_m;
      const Eigen::Vector3d axis_w = T * (centreAxisOffset(g) + Eigen::Vector3d(0.0, -along, 0.0));
      const Eigen::Vector3d groove_axis = twin.rollerGroovePose(r.index) * Eigen::Vector3d(0.0, 0.0, g.width_m / std::sqrt(2.0));
      // The two rollers' asymmetries differ, so the billet cannot sit in both exactly: the
      // mismatch of their turns times the half diagonal bounds what is left.
      const double slack = std::abs(0.5 * (r1.groove_asymmetry_rad - r3.groove_asymmetry_rad)) * g.width_m + 30e-6;
      EXPECT_NEAR(axis_w.x(), groove_axis.x(), slack) << seed;
      EXPECT_NEAR(axis_w.z(), groove_axis.z(), slack) << seed;
    }
  }
}

TEST(TwinPerturbations, PushesAreOrnsteinUhlenbeckWithTheirSigmaAndCorrelationTime) {
  TwinConfig c;
  c.perturbations.push_force_sigma_n = Eigen::Vector3d(100.0, 0.0, 300.0);
  c.perturbations.push_torque_sigma_nm = Eigen::Vector3d(0.0, 40.0, 0.0);
  c.perturbations.push_correlation_time_s = 0.2;
  c.physics.time_step_s = 0.002;
  Twin twin(c, 4);
  ASSERT_EQ(twin.pushCells().size(), 8u);  // 8 m of cleaning, 1 m cells
  const int lag = static_cast<int>(std::lround(0.2 / c.physics.time_step_s));
  std::vector<std::vector<double>> fz(8), ty(8), fy(8);
  for (int i = 0; i < 25000; ++i) {  // 50 s = 250 correlation times
    twin.step();
    const std::vector<PushCellTruth> cells = twin.pushCells();
    for (std::size_t k = 0; k < cells.size(); ++k) {
      fz[k].push_back(cells[k].force_n.z());
      ty[k].push_back(cells[k].torque_nm.y());
      fy[k].push_back(cells[k].force_n.y());
    }
  }
  std::vector<double> all_fz, all_ty;
  double corr = 0.0;
  for (std::size_t k = 0; k < 8; ++k) {
    all_fz.insert(all_fz.end(), fz[k].begin(), fz[k].end());
    all_ty.insert(all_ty.end(), ty[k].begin(), ty[k].end());
    const Moments m = moments(fz[k]);
    double c_lag = 0.0;
    for (std::size_t i = 0; i + lag < fz[k].size(); ++i) c_lag += (fz[k][i] - m.mean) * (fz[k][i + lag] - m.mean);
    corr += c_lag / ((fz[k].size() - lag) * m.sd * m.sd) / 8.0;
    for (double v : fy[k]) EXPECT_EQ(v, 0.0);
  }
  // 2000 independent correlation times: about 3 % standard error on sigma.
  EXPECT_NEAR(moments(all_fz).sd, 300.0, 0.1 * 300.0);
  EXPECT_NEAR(moments(all_ty).sd, 40.0, 0.1 * 40.0);
  EXPECT_NEAR(corr, std::exp(-1.0), 0.06);  // autocorrelation at one correlation time
}

/// How a running billet's pose answers a constant push (one cell over the whole section, so it
/// acts at the billet's axis at Y = 5), against the same run without it.
struct PushResponse {
  Eigen::Vector3d force, torque;  // applied, world; torque about the centre of mass
  Eigen::Vector3d com_shift;      // m
  double roll_change;             // rad
};
constexpr double kPushTestStiffness = 2e7;  // N/m: deflections well above the solver's noise
PushResponse respondTo(const Eigen::Vector3d& force_sigma, const Eigen::Vector3d& torque_sigma, double friction) {
  std::uint64_t seed = 21;
  auto run = [&](bool pushes) {
    TwinConfig c;
    c.physics.friction = friction;
    c.line.roller_surface_speed_m_s = friction > 0.0 ? 0.2 : 0.0;  // without friction nothing drives it
    c.physics.contact_stiffness_n_m = kPushTestStiffness;
    c.physics.contact_damping_n_s_m = 2e-3 * kPushTestStiffness;
    c.physics.creep_coefficient_n = 1e6;
    c.physics.solver_iterations = 40;
    c.physics.solver_residual_threshold = 0.0;
    c.perturbations.push_correlation_length_m = 8.0;  // one cell
    if (pushes) {
      c.perturbations.push_force_sigma_n = force_sigma;
      c.perturbations.push_torque_sigma_nm = torque_sigma;
      c.perturbations.push_correlation_time_s = 1e9;  // constant over the test
      c.perturbations.push_history_every_steps = 1;
    }
    if (pushes) {  // a seed whose (constant) push is at least half its sigma
      for (; seed < 1000; ++seed) {
        const PushCellTruth cell = Twin(c, seed).pushCells().front();
        if ((cell.force_n.cwiseAbs().array() >= 0.5 * force_sigma.array()).all() &&
            (cell.torque_nm.cwiseAbs().array() >= 0.5 * torque_sigma.array()).all())
          break;
      }
    }
    auto twin = std::make_unique<Twin>(c, seed);
    twin->addBillet(billetOfLength(6.0), {}, 8.0);  // over the rollers at 3, 5 and 7 throughout
    twin->stepFor(3.0);
    return twin;
  };
  const auto pushed = run(true);
  const auto quiet = run(false);  // the same seed: perturbations off, so the same line anyway
  const BilletMassProperties m = billetMassProperties(billetOfLength(6.0));
  const Eigen::Vector3d com_q = quiet->billetPose(0) * m.centroid_in_b;
  const Eigen::Vector3d com_p = pushed->billetPose(0) * m.centroid_in_b;
  const PushSample& s = pushed->pushHistory(0).back();
  return {s.force_n, s.torque_nm, com_p - com_q,
          angles(pushed->billetPose(0)).roll_rad - angles(quiet->billetPose(0)).roll_rad};
}

TEST(TwinPerturbations, PushesMoveTheBilletByForceOverContactStiffness) {
  // Each roller: two walls at 45 degrees, two points of stiffness k on each: 2k laterally and
  // 2k vertically. Roll about the centre axis deflects each point normally by the roll times
  // its distance from the face's middle (the carrying span runs from the relief, 15 mm, to the
  // flat's end at L - r = 136 mm along the face).
  const double k = kPushTestStiffness;
  const int rollers = 3;
  const double k_lateral = 2.0 * k * rollers;
  const double span_lo = 0.015 - 0.07, span_hi = 0.136 - 0.07;
  const double k_roll = rollers * 2.0 * k * (span_lo * span_lo + span_hi * span_hi);
  // Frictionless walls: the push is carried by the normal springs alone, exactly.
  const PushResponse lateral = respondTo({2000.0, 0.0, 0.0}, Eigen::Vector3d::Zero(), 0.0);
  ASSERT_GT(std::abs(lateral.force.x()), 500.0);
  EXPECT_NEAR(lateral.com_shift.x() * k_lateral / lateral.force.x(), 1.0, 0.03);
  const PushResponse vertical = respondTo({0.0, 0.0, 1500.0}, Eigen::Vector3d::Zero(), 0.0);
  ASSERT_GT(std::abs(vertical.force.z()), 500.0);
  EXPECT_NEAR(vertical.com_shift.z() * k_lateral / vertical.force.z(), 1.0, 0.03);
  const PushResponse roll = respondTo(Eigen::Vector3d::Zero(), {0.0, 150.0, 0.0}, 0.0);
  ASSERT_GT(std::abs(roll.torque.y()), 50.0);
  EXPECT_NEAR(roll.roll_change * k_roll / roll.torque.y(), 1.0, 0.03);
  // With friction (and creep, the billet running) the contacts also carry tangential stress
  // locked in by their history: the same order of magnitude, in the push's direction.
  for (const auto& [force, torque, axis] :
       {std::tuple{Eigen::Vector3d(2000.0, 0.0, 0.0), Eigen::Vector3d::Zero().eval(), 0},
        std::tuple{Eigen::Vector3d(0.0, 0.0, 1500.0), Eigen::Vector3d::Zero().eval(), 2},
        std::tuple{Eigen::Vector3d::Zero().eval(), Eigen::Vector3d(0.0, 150.0, 0.0), 4}}) {
    const PushResponse r = respondTo(force, torque, 0.4);
    const double ratio = axis == 4 ? r.roll_change * k_roll / r.torque.y() : r.com_shift[axis] * k_lateral / r.force[axis];
    EXPECT_GT(ratio, 0.2) << axis;
    EXPECT_LT(ratio, 6.0) << axis;
  }
}

/// Mean |change| of a billet section's pose between passing the detection station (Y = 0) and
/// the 3D camera (Y = 10), over seeds, with every perturbation scaled by `scale`.
SectionPose poseChange(double scale) {
  SectionPose mean{0.0, 0.0, 0.0, 0.0};
  const int seeds = 4;
  for (int seed = 1; seed <= seeds; ++seed) {
    TwinConfig c;
    c.line.roller_surface_speed_m_s = 0.5;  // the same geometry, sooner
    PerturbationConfig& p = c.perturbations;
    p.roller_height_sigma_m = 0.0003 * scale;
    p.roller_lateral_sigma_m = 0.0003 * scale;
    p.roller_eccentricity_sigma_m = 0.0001 * scale;
    p.groove_asymmetry_sigma_rad = deg(0.15) * scale;
    p.push_force_sigma_n = Eigen::Vector3d(100.0, 0.0, 100.0) * scale;
    p.push_torque_sigma_nm = Eigen::Vector3d(0.0, 10.0, 10.0) * scale;
    Twin twin(c, static_cast<std::uint64_t>(seed));
    const double along = 3.0;
    const int id = twin.addBillet(billetOfLength(6.0), {}, 0.0);
    auto headAt = [&](double y) {
      const double give_up_s = twin.timeS() + 2.0 * (y - twin.billetPose(id).translation().y()) / c.line.roller_surface_speed_m_s;
      while (twin.billetPose(id).translation().y() < y && twin.timeS() < give_up_s) twin.step();
      EXPECT_GE(twin.billetPose(id).translation().y(), y) << "the billet did not get there";
      return sectionPose(twin.billetPose(id), along);
    };
    const SectionPose at_detection = headAt(along + c.line.detection_y_m);
    const SectionPose at_camera = headAt(along + c.line.camera3d_y_m);
    mean.lateral_m += std::abs(at_camera.lateral_m - at_detection.lateral_m) / seeds;
    mean.height_m += std::abs(at_camera.height_m - at_detection.height_m) / seeds;
    mean.roll_rad += std::abs(at_camera.roll_rad - at_detection.roll_rad) / seeds;
    mean.yaw_rad += std::abs(at_camera.yaw_rad - at_detection.yaw_rad) / seeds;
  }
  return mean;
}

TEST(TwinPerturbations, MorePerturbationMovesTheBilletMoreBetweenDetectionAndCamera) {
  const SectionPose none = poseChange(0.0), some = poseChange(1.0), more = poseChange(3.0);
  EXPECT_LT(none.lateral_m, 0.01e-3);
  EXPECT_LT(none.height_m, 0.02e-3);
  EXPECT_LT(none.roll_rad, deg(0.002));
  EXPECT_LT(none.yaw_rad, deg(0.001));
  EXPECT_GT(some.lateral_m, 5.0 * none.lateral_m);
  EXPECT_GT(some.height_m, 5.0 * none.height_m);
  EXPECT_GT(some.roll_rad, 5.0 * none.roll_rad);
  EXPECT_GT(some.yaw_rad, 5.0 * none.yaw_rad);
  // The billet's response is close to linear in the perturbations: three times as much.
  EXPECT_GT(more.lateral_m, 2.0 * some.lateral_m);
  EXPECT_GT(more.height_m, 2.0 * some.height_m);
  EXPECT_GT(more.roll_rad, 2.0 * some.roll_rad);
  EXPECT_GT(more.yaw_rad, 2.0 * some.yaw_rad);
  RecordProperty("lateral_mm_some", std::to_string(some.lateral_m * 1e3));
  RecordProperty("roll_deg_some", std::to_string(some.roll_rad * 180.0 / kPi));
}

}  // namespace
}  // namespace billetmark::sim
