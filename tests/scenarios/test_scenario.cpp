// Scenario files: inheritance, overrides, and bad input refused with file, line and key path.
#include <gtest/gtest.h>

#include "scenarios/config_error.hpp"
#include "scenarios/scenario.hpp"

using billetmark::scenarios::ConfigError;
using billetmark::scenarios::loadScenario;
using billetmark::scenarios::parseScenario;

namespace {
std::string errorOf(const std::string& yaml, std::vector<std::string> sets = {}) {
  try {
    parseScenario(yaml, "s.yaml", sets);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(Scenario, DefaultsAndKeys) {
  const auto s = parseScenario("name: x\nmode: line\nline:\n  speed_m_s: 1.0\nexpect:\n  p95_dev_mm_max: 2\n", "s.yaml");
  EXPECT_EQ(s.name, "x");
  EXPECT_EQ(s.mode, "line");
  EXPECT_DOUBLE_EQ(s.speed_m_s, 1.0);
  EXPECT_DOUBLE_EQ(*s.expect.p95_dev_mm_max, 2.0);
  EXPECT_FALSE(s.expect.fully_covered_min.has_value());
  EXPECT_DOUBLE_EQ(s.billet_length_m, 14.0);
}

TEST(Scenario, UnknownKeyNamesFileLineAndPath) {
  const std::string e = errorOf("name: x\nline:\n  sped_m_s: 1.0\n");
  EXPECT_NE(e.find("s.yaml:3"), std::string::npos) << e;
  EXPECT_NE(e.find("line.sped_m_s"), std::string::npos) << e;
  EXPECT_NE(e.find("unknown key"), std::string::npos) << e;
}

TEST(Scenario, WrongTypesAndRangesAreRefused) {
  EXPECT_NE(errorOf("line:\n  speed_m_s: fast\n").find("expected a number"), std::string::npos);
  EXPECT_NE(errorOf("line:\n  speed_m_s: -1\n").find("out of range"), std::string::npos);
  EXPECT_NE(errorOf("mode: magic\n").find("not one of"), std::string::npos);
  EXPECT_NE(errorOf("trials: 2.5\n").find("integer"), std::string::npos);
  EXPECT_NE(errorOf("perturbations:\n  push_force_sigma_n: [1, 2]\n").find("[x, y, z]"), std::string::npos);
  EXPECT_NE(errorOf("flaws:\n  min_length_mm: 300\n  max_length_mm: 100\n").find("max_length_mm"), std::string::npos);
  EXPECT_NE(errorOf("line: [1\n").find("not valid YAML"), std::string::npos);
}

TEST(Scenario, OverridesWinAndAreChecked) {
  const auto s = parseScenario("line:\n  speed_m_s: 0.2\n", "s.yaml", {"line.speed_m_s=1.5", "seed=7"});
  EXPECT_DOUBLE_EQ(s.speed_m_s, 1.5);
  EXPECT_EQ(s.seed, 7u);
  EXPECT_NE(errorOf("name: x\n", {"line.speed=2"}).find("--set"), std::string::npos);
  EXPECT_NE(errorOf("name: x\n", {"nonsense"}).find("key.path=value"), std::string::npos);
}

TEST(Scenario, ShippedFilesLoadAndInheritTheNominalLine) {
  const std::string dir = BILLETMARK_SCENARIO_DIR;
  for (const char* f : {"nominal", "nominal_none", "fig9", "vibration_low", "vibration_medium", "vibration_high",
                        "rotation", "lateral_drift", "lighting_change", "fast_line_1ms", "fast_line_2ms",
                        "sensor_dropout", "back_to_back", "two_flaws", "billet_ends", "wheel_slip",
                        "wheel_slip_unscaled", "wheel_slip_varying"}) {
    const auto s = loadScenario(dir + "/" + f + ".yaml");
    EXPECT_EQ(s.name, f);
    EXPECT_GT(s.roller_height_sigma_mm, 0.0) << f;  // every one builds on the nominal line
  }
  EXPECT_EQ(loadScenario(dir + "/nominal_none.yaml").mode, "none");
  EXPECT_DOUBLE_EQ(loadScenario(dir + "/fast_line_2ms.yaml").speed_m_s, 2.0);
  const auto slip = loadScenario(dir + "/wheel_slip.yaml");
  EXPECT_DOUBLE_EQ(slip.e1_slip_fraction, 0.003);
  EXPECT_DOUBLE_EQ(slip.e2_slip_fraction, 0.0);
  EXPECT_TRUE(slip.e1_scale_from_e2);
  const auto unscaled = loadScenario(dir + "/wheel_slip_unscaled.yaml");
  EXPECT_DOUBLE_EQ(unscaled.e1_slip_fraction, 0.003);
  EXPECT_FALSE(unscaled.e1_scale_from_e2);
  const auto varying = loadScenario(dir + "/wheel_slip_varying.yaml");
  EXPECT_DOUBLE_EQ(varying.e1_slip_sigma, 0.001);
  EXPECT_TRUE(varying.e1_scale_from_e2);
  EXPECT_TRUE(varying.fusion_along_from_descriptor);
  EXPECT_DOUBLE_EQ(varying.descriptor_search_half_along_mm, 40.0);
  EXPECT_DOUBLE_EQ(varying.descriptor_search_half_mm, 8.0) << "across, the window stays the nominal one";
}

TEST(Scenario, FlawsAtTheEndsAndTheAlarmsBound) {
  const auto d = parseScenario("name: x\n", "s.yaml");
  EXPECT_DOUBLE_EQ(d.flaw_head_margin_mm, 300.0);
  EXPECT_DOUBLE_EQ(d.flaw_tail_margin_mm, 1900.0);
  EXPECT_FALSE(d.flaws_at_ends);
  EXPECT_FALSE(d.expect.alarms_max.has_value());
  const auto s = parseScenario("flaws:\n  at_ends: true\n  head_margin_mm: 5\n  tail_margin_mm: 7\nexpect:\n  alarms_max: 0\n",
                               "s.yaml");
  EXPECT_TRUE(s.flaws_at_ends);
  EXPECT_DOUBLE_EQ(s.flaw_head_margin_mm, 5.0);
  EXPECT_DOUBLE_EQ(s.flaw_tail_margin_mm, 7.0);
  ASSERT_TRUE(s.expect.alarms_max.has_value());
  EXPECT_EQ(*s.expect.alarms_max, 0);
  // Margins that leave the longest flaw no room (with 300 mm to spare) are refused by name.
  const std::string e = errorOf("billet:\n  length_m: 6\nflaws:\n  head_margin_mm: 3000\n  tail_margin_mm: 2500\n");
  EXPECT_NE(e.find("flaws.head_margin_mm (3000)"), std::string::npos) << e;
  EXPECT_NE(errorOf("flaws:\n  tail_margin_mm: -1\n").find("out of range"), std::string::npos);
  for (const char* bad : {"-1", "2.5", "1e30"}) {
    EXPECT_NE(errorOf(std::string("expect:\n  alarms_max: ") + bad + "\n").find("expected an integer in [0, 1000000]"),
              std::string::npos)
        << bad;
    EXPECT_NE(errorOf(std::string("expect:\n  unmarked_max: ") + bad + "\n").find("expected an integer"),
              std::string::npos)
        << bad;
  }
}

TEST(Scenario, MissingFileIsAClearError) {
  try {
    loadScenario("/nonexistent/x.yaml");
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("cannot open"), std::string::npos);
  }
}
