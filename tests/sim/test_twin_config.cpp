// Configuration of the twin: defaults hold, and every impossible setting is refused by name.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/twin.hpp"
#include "twin_test_support.hpp"

namespace billetmark::sim {
namespace {

using namespace billetmark::sim::testing;

TEST(TwinConfig, DefaultsAreValidAndDescribeTheDefaultLine) {
  const TwinConfig c;
  EXPECT_EQ(c.validate(), "");
  EXPECT_DOUBLE_EQ(c.line.roller_pitch_m, 2.0);
  EXPECT_DOUBLE_EQ(c.line.roller_surface_speed_m_s, 0.2);
  EXPECT_DOUBLE_EQ(c.line.camera3d_y_m, 10.0);
  EXPECT_NEAR(c.line.chalk_y_m - c.line.camera3d_y_m, 1.8, 1e-12);
  EXPECT_DOUBLE_EQ(c.line.cleaning_end_y_m - c.line.cleaning_start_y_m, 8.0);
  ASSERT_EQ(c.encoders.size(), 2u);
  EXPECT_EQ(c.encoders[0].name, "E1");
  EXPECT_DOUBLE_EQ(c.encoders[0].y_m, 0.0);
  EXPECT_EQ(c.encoders[1].name, "E2");
  EXPECT_DOUBLE_EQ(c.encoders[1].y_m, 10.0);
  EXPECT_DOUBLE_EQ(c.manipulator.chalk_width_m, 0.008);
  EXPECT_NEAR(c.manipulator.T_world_M.translation().y(), 11.8, 1e-12);
  EXPECT_GT(c.manipulator.T_world_M.translation().z(), nominalRidgeZ(c, BilletGeometry{}));
  // Rollers reach from before detection to beyond the chalk.
  const std::vector<double> ys = c.line.rollerYs();
  ASSERT_FALSE(ys.empty());
  EXPECT_LT(ys.front(), c.line.detection_y_m - BilletGeometry{}.length_m);
  EXPECT_GT(ys.back(), c.line.chalk_y_m + BilletGeometry{}.length_m);
  for (std::size_t k = 1; k < ys.size(); ++k) EXPECT_NEAR(ys[k] - ys[k - 1], 2.0, 1e-12);
}

TEST(TwinConfig, ValidateNamesTheBadField) {
  struct Case {
    const char* field;
    void (*spoil)(TwinConfig&);
  };
  const Case cases[] = {
      {"line.roller_pitch_m", [](TwinConfig& c) { c.line.roller_pitch_m = 0.0; }},
      {"line.roller_pitch_m", [](TwinConfig& c) { c.line.roller_pitch_m = -2.0; }},
      {"line.last_roller_y_m", [](TwinConfig& c) { c.line.last_roller_y_m = c.line.first_roller_y_m - 1.0; }},
      {"line.last_roller_y_m", [](TwinConfig& c) { c.line.last_roller_y_m = 11.0; }},
      {"line.first_roller_y_m", [](TwinConfig& c) { c.line.first_roller_y_m = 0.5; }},
      {"line.groove_depth_m", [](TwinConfig& c) { c.line.groove_depth_m = 0.0; }},
      {"line.groove_bottom_relief_m", [](TwinConfig& c) { c.line.groove_bottom_relief_m = 0.5; }},
      {"line.roller_contact_radius_m", [](TwinConfig& c) { c.line.roller_contact_radius_m = -0.1; }},
      {"line.roller_surface_speed_m_s", [](TwinConfig& c) { c.line.roller_surface_speed_m_s = -0.2; }},
      {"line.chalk_y_m", [](TwinConfig& c) { c.line.chalk_y_m = 9.0; }},
      {"line.cleaning_end_y_m", [](TwinConfig& c) { c.line.cleaning_end_y_m = 0.5; }},
      {"physics.time_step_s", [](TwinConfig& c) { c.physics.time_step_s = 0.0; }},
      {"physics.time_step_s", [](TwinConfig& c) { c.physics.time_step_s = 0.05; }},
      {"physics.solver_iterations", [](TwinConfig& c) { c.physics.solver_iterations = 0; }},
      {"physics.friction", [](TwinConfig& c) { c.physics.friction = -0.1; }},
      {"physics.restitution", [](TwinConfig& c) { c.physics.restitution = 1.5; }},
      {"physics.contact_stiffness_n_m", [](TwinConfig& c) { c.physics.contact_stiffness_n_m = std::nan(""); }},
      {"physics.contact_threshold_m", [](TwinConfig& c) { c.physics.contact_threshold_m = 0.0; }},
      {"physics.roller_lead_in_m", [](TwinConfig& c) { c.physics.roller_lead_in_m = -0.01; }},
      {"physics.roller_lead_in_m", [](TwinConfig& c) { c.physics.roller_lead_in_m = 0.08; }},  // > R / 2
      {"physics.roller_lead_in_m",
       [](TwinConfig& c) {
         c.physics.roller_wake_margin_m = 0.05;
         c.physics.roller_lead_in_m = 0.06;
       }},
      {"perturbations.roller_height_sigma_m", [](TwinConfig& c) { c.perturbations.roller_height_sigma_m = -1e-3; }},
      {"perturbations.roller_lateral_sigma_m", [](TwinConfig& c) { c.perturbations.roller_lateral_sigma_m = 0.1; }},
      {"perturbations.roller_eccentricity_sigma_m",
       [](TwinConfig& c) { c.perturbations.roller_eccentricity_sigma_m = -1.0; }},
      {"perturbations.groove_asymmetry_sigma_rad", [](TwinConfig& c) { c.perturbations.groove_asymmetry_sigma_rad = 0.5; }},
      {"perturbations.push_force_sigma_n",
       [](TwinConfig& c) { c.perturbations.push_force_sigma_n = Eigen::Vector3d(1.0, -1.0, 0.0); }},
      {"perturbations.push_correlation_time_s", [](TwinConfig& c) { c.perturbations.push_correlation_time_s = 0.0; }},
      {"perturbations.push_correlation_length_m", [](TwinConfig& c) { c.perturbations.push_correlation_length_m = -1.0; }},
      {"encoders[1].pulses_per_revolution", [](TwinConfig& c) { c.encoders[1].pulses_per_revolution = 0; }},
      {"encoders[0].counts_per_pulse", [](TwinConfig& c) { c.encoders[0].counts_per_pulse = 3; }},
      {"encoders[0].wheel_diameter_m", [](TwinConfig& c) { c.encoders[0].wheel_diameter_m = 0.0; }},
      {"encoders[1].slip_fraction", [](TwinConfig& c) { c.encoders[1].slip_fraction = 1.0; }},
      {"encoders[0].slip_correlation_length_m", [](TwinConfig& c) { c.encoders[0].slip_correlation_length_m = 0.0; }},
      {"manipulator.max_speed_m_s", [](TwinConfig& c) { c.manipulator.max_speed_m_s = 0.0; }},
      {"manipulator.max_acceleration_m_s2", [](TwinConfig& c) { c.manipulator.max_acceleration_m_s2 = -1.0; }},
      {"manipulator.tool_axis_in_m", [](TwinConfig& c) { c.manipulator.tool_axis_in_m = Eigen::Vector3d(0, 0, -2); }},
      {"manipulator.T_world_M", [](TwinConfig& c) { c.manipulator.T_world_M.linear()(0, 0) = 2.0; }},
      {"manipulator.workspace_max_m", [](TwinConfig& c) { c.manipulator.workspace_max_m.x() = -1.0; }},
      {"manipulator.home_m", [](TwinConfig& c) { c.manipulator.home_m = Eigen::Vector3d(0, 0, 1.0); }},
      {"manipulator.chalk_travel_m", [](TwinConfig& c) { c.manipulator.chalk_travel_m = 0.0; }},
      {"manipulator.chalk_width_m", [](TwinConfig& c) { c.manipulator.chalk_width_m = -0.008; }},
      {"travel_m",
       [](TwinConfig& c) {
         c.line.roller_surface_speed_m_s = 0.0;
         c.travel_m = 5.0;
       }},
      {"max_run_time_s",
       [](TwinConfig& c) {
         c.travel_m = 100.0;
         c.max_run_time_s = 10.0;
       }},
  };
  for (const Case& kase : cases) {
    TwinConfig c;
    kase.spoil(c);
    const std::string problems = c.validate();
    EXPECT_NE(problems.find(kase.field), std::string::npos) << "field " << kase.field << ", got: '" << problems << "'";
    // The twin refuses the same config with the same text.
    try {
      Twin twin(c, 1);
      ADD_FAILURE() << "Twin accepted a config with a bad " << kase.field;
    } catch (const std::invalid_argument& e) {
      EXPECT_EQ(std::string(e.what()), problems);
    }
  }
}

TEST(TwinConfig, ZeroSpeedIsFineWithoutATravelRequest) {
  TwinConfig c;
  c.line.roller_surface_speed_m_s = 0.0;
  EXPECT_EQ(c.validate(), "");
}

TEST(TwinConfig, BilletsTheGrooveCannotCarryAreRefusedByName) {
  const LineConfig line;
  EXPECT_EQ(validateBillet(BilletGeometry{}, line), "");
  struct Case {
    const char* field;
    const char* words;
    void (*spoil)(BilletGeometry&);
  };
  const Case cases[] = {
      {"billet.width_m", "wider than the groove", [](BilletGeometry& g) { g.width_m = 0.200; }},
      {"billet.width_m", "too narrow", [](BilletGeometry& g) { g.width_m = 0.015; g.corner_radius_m = 0.001; }},
      {"billet.width_m", "> 0", [](BilletGeometry& g) { g.width_m = 0.0; }},
      {"billet.corner_radius_m", "width_m / 2", [](BilletGeometry& g) { g.corner_radius_m = 0.08; }},
      {"billet.length_m", "shorter than line.roller_pitch_m", [](BilletGeometry& g) { g.length_m = 1.5; }},
      {"billet.density_kg_m3", "> 0", [](BilletGeometry& g) { g.density_kg_m3 = 0.0; }},
      {"billet.bow_m", "0.05", [](BilletGeometry& g) { g.bow_m = 0.2; }},
      {"billet.twist_rad_per_m", "0.2 rad", [](BilletGeometry& g) { g.twist_rad_per_m = 0.1; }},
  };
  Twin twin(TwinConfig{}, 1);
  for (const Case& kase : cases) {
    BilletGeometry g;
    kase.spoil(g);
    const std::string problems = validateBillet(g, line);
    EXPECT_NE(problems.find(kase.field), std::string::npos) << kase.field << ": " << problems;
    EXPECT_NE(problems.find(kase.words), std::string::npos) << kase.field << ": " << problems;
    EXPECT_THROW(twin.addBillet(g, {}, 0.0), std::invalid_argument) << kase.field;
  }
  EXPECT_EQ(twin.billetCount(), 0);
}

TEST(TwinConfig, FlawsOffTheBilletAreRefusedByName) {
  const BilletGeometry g = billetOfLength(6.0);
  FlawLine ok;
  EXPECT_EQ(validateFlaws({ok}, g), "");
  FlawLine bad_across = ok;
  bad_across.across_m = 0.2;
  FlawLine past_tail = ok;
  past_tail.id = 1;
  past_tail.start_m = 5.9;
  past_tail.length_m = 0.2;
  FlawLine same_id = ok;
  const std::string problems = validateFlaws({ok, bad_across, past_tail, same_id}, g);
  EXPECT_NE(problems.find("flaws[1].across_m"), std::string::npos) << problems;
  EXPECT_NE(problems.find("flaws[2].length_m"), std::string::npos) << problems;
  EXPECT_NE(problems.find("flaws[3].id"), std::string::npos) << problems;
  Twin twin(TwinConfig{}, 1);
  EXPECT_THROW(twin.addBillet(g, {ok, bad_across}, 0.0), std::invalid_argument);
  EXPECT_NO_THROW(twin.addBillet(g, {ok}, 0.0));
}

}  // namespace
}  // namespace billetmark::sim
