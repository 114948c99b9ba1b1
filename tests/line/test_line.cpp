// The line's metrics (DESIGN.md, "Metrics"), the HAL's counter arithmetic, and the controller's
// configuration checks.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "hal/devices.hpp"
#include "line/controller.hpp"
#include "line/metrics.hpp"

using billetmark::line::ChalkSample;
using billetmark::line::measureDeviation;
using billetmark::sim::BilletFace;
using billetmark::sim::FlawLine;

namespace {

FlawLine flaw() {
  FlawLine f;
  f.face = BilletFace::kA;
  f.across_m = 0.050;
  f.start_m = 1.000;
  f.length_m = 0.100;
  f.width_m = 0.001;
  return f;
}

/// A chalk line on `face` at `across`, from `a0` to `a1` along the billet, a point every 0.5 mm.
std::vector<ChalkSample> chalkLine(BilletFace face, double across, double a0, double a1) {
  std::vector<ChalkSample> out;
  for (double a = a0; a <= a1 + 1e-12; a += 0.0005) out.push_back({face, across, a});
  return out;
}

}  // namespace

TEST(Metrics, ChalkOnTheFlawCoversItFully) {
  const auto d = measureDeviation(flaw(), chalkLine(BilletFace::kA, 0.050, 0.995, 1.105), 0.008);
  EXPECT_NEAR(d.mean_abs_dev_m, 0.0, 1e-12);
  EXPECT_NEAR(d.covered_fraction, 1.0, 1e-12);
  EXPECT_TRUE(d.fully_covered);
  EXPECT_NEAR(d.start_offset_m, -0.005, 1e-9);
  EXPECT_NEAR(d.end_offset_m, 0.005, 1e-9);
}

TEST(Metrics, CoverageIsDeviationPlusHalfFlawWithinHalfChalk) {
  // 8 mm chalk, 1 mm flaw: covered while |d| + 0.5 <= 4 mm.
  const auto in = measureDeviation(flaw(), chalkLine(BilletFace::kA, 0.0535, 0.99, 1.11), 0.008);
  EXPECT_NEAR(in.mean_abs_dev_m, 0.0035, 1e-9);
  EXPECT_TRUE(in.fully_covered);
  const auto out = measureDeviation(flaw(), chalkLine(BilletFace::kA, 0.0536, 0.99, 1.11), 0.008);
  EXPECT_NEAR(out.covered_fraction, 0.0, 1e-12);
  EXPECT_FALSE(out.fully_covered);
  EXPECT_NEAR(out.max_abs_dev_m, 0.0036, 1e-9);
}

TEST(Metrics, SignedDeviationTellsTheSideOfTheFlawTheChalkIsOn) {
  // Chalk 3.5 mm past the flaw in the face's across direction, then 2 mm short of it.
  const auto past = measureDeviation(flaw(), chalkLine(BilletFace::kA, 0.0535, 0.99, 1.11), 0.008);
  EXPECT_NEAR(past.mean_dev_m, 0.0035, 1e-9);
  const auto short_of = measureDeviation(flaw(), chalkLine(BilletFace::kA, 0.048, 0.99, 1.11), 0.008);
  EXPECT_NEAR(short_of.mean_dev_m, -0.002, 1e-9);
  EXPECT_NEAR(short_of.mean_abs_dev_m, 0.002, 1e-9);
  // A chalk line that crosses the flaw: the sides cancel in the signed mean, not in |d|.
  std::vector<ChalkSample> slanted;
  for (double a = 0.99; a <= 1.11 + 1e-12; a += 0.0005) slanted.push_back({BilletFace::kA, 0.050 + 0.02 * (a - 1.05), a});
  const auto cross = measureDeviation(flaw(), slanted, 0.008);
  EXPECT_NEAR(cross.mean_dev_m, 0.0, 1e-5);
  EXPECT_GT(cross.mean_abs_dev_m, 0.0004);
}

TEST(Metrics, ChalkThatStopsHalfWayCoversHalf) {
  const auto d = measureDeviation(flaw(), chalkLine(BilletFace::kA, 0.050, 0.99, 1.050), 0.008);
  EXPECT_NEAR(d.covered_fraction, 0.5, 0.02);
  EXPECT_FALSE(d.fully_covered);
}

TEST(Metrics, ChalkOnTheOtherFaceDoesNotCount) {
  const auto d = measureDeviation(flaw(), chalkLine(BilletFace::kB, 0.050, 0.99, 1.11), 0.008);
  EXPECT_EQ(d.samples_with_chalk, 0);
  EXPECT_TRUE(std::isnan(d.mean_abs_dev_m));
  EXPECT_TRUE(std::isnan(d.mean_dev_m));
  EXPECT_EQ(d.covered_fraction, 0.0);
}

TEST(Metrics, NoChalkAtAllIsNotCovered) {
  const auto d = measureDeviation(flaw(), {}, 0.008);
  EXPECT_EQ(d.covered_fraction, 0.0);
  EXPECT_FALSE(d.fully_covered);
  EXPECT_TRUE(std::isnan(d.start_offset_m));
}

TEST(CounterUnwrapper, Extends32BitCountsBothWays) {
  billetmark::hal::CounterUnwrapper u;
  EXPECT_EQ(u.update(4294967290u), 4294967290LL);
  EXPECT_EQ(u.update(5u), 4294967301LL);  // wrapped forward by 11
  EXPECT_EQ(u.update(4294967295u), 4294967295LL);  // back by 6
  EXPECT_EQ(u.update(4294967295u), 4294967295LL);
}

TEST(Controller, ConfigurationIsCheckedByName) {
  billetmark::line::ControllerConfig c;
  EXPECT_EQ(c.validate(), "");
  c.chalk_offset_m = -1;
  c.tick_s = 0;
  c.fusion.h2_m = 0;
  c.mt_standoff_m = 0.1;  // nearer than the face is wide
  c.tail_frames_grace_s = -0.1;
  c.coverage_tolerance_mm = std::nan("");
  c.e1_standstill_s = 0;
  c.e1_scale_min_travel_m = 0;
  c.e1_scale_max_deviation = 0.5;
  const std::string e = c.validate();
  EXPECT_NE(e.find("controller.tail_frames_grace_s"), std::string::npos);
  EXPECT_NE(e.find("controller.coverage_tolerance_mm"), std::string::npos);
  EXPECT_NE(e.find("controller.e1_standstill_s"), std::string::npos);
  EXPECT_NE(e.find("controller.e1_scale_min_travel_m"), std::string::npos);
  EXPECT_NE(e.find("controller.e1_scale_max_deviation"), std::string::npos);
  EXPECT_NE(e.find("controller.chalk_offset_m"), std::string::npos);
  EXPECT_NE(e.find("controller.tick_s"), std::string::npos);
  EXPECT_NE(e.find("h2"), std::string::npos);
  EXPECT_NE(e.find("controller.mt_standoff_m"), std::string::npos);
}

TEST(Controller, ModesParseAndPrint) {
  for (const char* m : {"none", "projection", "descriptor", "fused", "line"}) {
    billetmark::line::RelocMode mode;
    ASSERT_TRUE(billetmark::line::parseRelocMode(m, mode)) << m;
    EXPECT_STREQ(billetmark::line::toString(mode), m);
  }
  billetmark::line::RelocMode mode;
  EXPECT_FALSE(billetmark::line::parseRelocMode("sift", mode));
}
