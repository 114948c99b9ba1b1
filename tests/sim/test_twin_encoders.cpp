// Measuring-wheel encoders: counts follow the billet's travel under the wheel, quantized, with
// slip, and wrap at 32 bits.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <vector>

#include "sim/twin.hpp"
#include "twin_test_support.hpp"

namespace billetmark::sim {
namespace {

using namespace billetmark::sim::testing;

TEST(TwinEncoders, CountsMatchTheTravelUnderTheWheelAndWrapAt32Bits) {
  TwinConfig c;
  c.encoders[0].initial_count = 0xFFFFFFFFu - 3000u;  // wraps within the first 0.2 m
  Twin twin(c, 1);
  const int id = twin.addBillet(billetOfLength(4.0), {}, 0.5);  // under E1 (Y = 0), not E2 (Y = 10)
  const double y0 = twin.billetPose(id).translation().y();
  twin.stepFor(10.0);
  const double travel = twin.billetPose(id).translation().y() - y0;
  const EncoderTruth e1 = twin.encoderTruth(0);
  const double cpm = c.encoders[0].countsPerMetre();
  EXPECT_EQ(twin.numEncoders(), 2);
  EXPECT_NEAR(cpm, 2500 * 4 / (kPi * 0.2), 1e-9);
  EXPECT_EQ(e1.billet_id, id);
  // The wheel engages on the first step: it misses at most one step of travel.
  EXPECT_NEAR(e1.billet_travel_m, travel, 2.0 * 0.2 * c.physics.time_step_s);
  EXPECT_NEAR(e1.wheel_travel_m, e1.billet_travel_m, 1e-12);  // no slip configured
  EXPECT_NEAR(e1.counts, e1.billet_travel_m * cpm, 1e-6);
  const std::uint32_t raw = twin.encoderCount(0);
  EXPECT_LT(raw, c.encoders[0].initial_count);  // wrapped
  const std::uint32_t counted = raw - c.encoders[0].initial_count;  // modular difference
  EXPECT_EQ(counted, static_cast<std::uint32_t>(std::floor(e1.counts)));
  EXPECT_NEAR(static_cast<double>(counted), travel * cpm, 1.0 + 2.0 * 0.2 * c.physics.time_step_s * cpm);
  // Nothing under E2 yet.
  EXPECT_EQ(twin.encoderCount(1), 0u);
  EXPECT_EQ(twin.encoderTruth(1).billet_id, -1);
}

TEST(TwinEncoders, SecondEncoderCountsOnceTheHeadReachesIt) {
  Twin twin(TwinConfig{}, 1);
  twin.addBillet(billetOfLength(4.0), {}, 9.5);
  twin.stepFor(5.0);  // the head travels 1 m: 0.5 m of it past E2
  EXPECT_NEAR(twin.encoderTruth(1).billet_travel_m, 0.5, 0.001);
  EXPECT_NEAR(static_cast<double>(twin.encoderCount(1)), 0.5 * TwinConfig{}.encoders[1].countsPerMetre(), 20.0);
}

TEST(TwinEncoders, SlipTakesItsShareAndVariesAsConfigured) {
  TwinConfig c;
  c.encoders[0].slip_fraction = 0.02;
  c.encoders[1].slip_fraction = 0.02;
  c.encoders[0].y_m = 2.5;
  c.encoders[1].y_m = 3.0;  // both under the billet for the whole 2 m
  c.encoders[1].slip_sigma = 0.005;
  c.encoders[1].slip_correlation_length_m = 0.05;
  c.line.roller_surface_speed_m_s = 1.0;
  std::vector<double> slips, errors;
  for (std::uint64_t seed = 1; seed <= 16; ++seed) {
    Twin twin(c, seed);
    twin.addBillet(billetOfLength(4.0), {}, 3.9);
    for (int i = 0; i < 2000; ++i) {  // 2 m = 40 correlation lengths
      twin.step();
      if (i % 10 == 0) slips.push_back(twin.encoderTruth(1).slip_now);
    }
    const EncoderTruth e0 = twin.encoderTruth(0), e1 = twin.encoderTruth(1);
    EXPECT_NEAR(e0.billet_travel_m, 2.0, 0.002);
    EXPECT_NEAR(e0.wheel_travel_m, 0.98 * e0.billet_travel_m, 1e-12);
    EXPECT_NEAR(e0.counts, 0.98 * e0.billet_travel_m * c.encoders[0].countsPerMetre(), 1e-6);
    errors.push_back(e1.wheel_travel_m - 0.98 * e1.billet_travel_m);
  }
  double mean = 0.0, var = 0.0;
  for (double s : slips) mean += s / slips.size();
  for (double s : slips) var += (s - mean) * (s - mean) / (slips.size() - 1);
  EXPECT_NEAR(mean, 0.02, 0.0015);
  EXPECT_NEAR(std::sqrt(var), 0.005, 0.001);
  // The accumulated error of an OU slip over S >> l: standard deviation sigma sqrt(2 l S).
  double rms = 0.0;
  for (double e : errors) rms += e * e / errors.size();
  const double expected = 0.005 * std::sqrt(2.0 * 0.05 * 2.0);
  EXPECT_GT(std::sqrt(rms), 0.5 * expected);
  EXPECT_LT(std::sqrt(rms), 1.6 * expected);
}

}  // namespace
}  // namespace billetmark::sim
