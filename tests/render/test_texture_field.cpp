// The surface texture's grain as pixels of different sizes record it (render/src/texture_field.cpp):
// the contrast factor the renderer gives the grain is checked against the value noise itself,
// averaged over a pixel's footprint by numerical integration.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <random>
#include <vector>

#include "texture_field.hpp"

namespace {

using billetmark::render::detail::grainContrastFactor;
using billetmark::render::detail::valueNoise;

/// Standard deviation of valueNoise averaged over w x w boxes (k x k samples each) at random places.
double boxAveragedSd(double w, int k, int places, std::uint32_t seed) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, 200.0);
  std::vector<double> v;
  v.reserve(static_cast<size_t>(places));
  for (int i = 0; i < places; ++i) {
    const double x = u(rng), y = u(rng);
    double s = 0.0;
    for (int a = 0; a < k; ++a) {
      for (int b = 0; b < k; ++b) s += valueNoise(x + (a + 0.5) / k * w, y + (b + 0.5) / k * w, seed);
    }
    v.push_back(s / (k * k));
  }
  double m = 0.0;
  for (double x : v) m += x;
  m /= static_cast<double>(v.size());
  double q = 0.0;
  for (double x : v) q += (x - m) * (x - m);
  return std::sqrt(q / static_cast<double>(v.size()));
}

TEST(GrainContrast, FollowsTheNoiseAveragedOverAPixel) {
  const std::uint32_t seed = 0x2545f491u;
  const double point = boxAveragedSd(1e-9, 1, 4000, seed);
  ASSERT_GT(point, 0.1);
  for (double w : {0.5, 1.0, 2.0}) {
    const double measured = boxAveragedSd(w, 10, 4000, seed) / point;
    EXPECT_NEAR(grainContrastFactor(w), measured, 0.03) << "footprint " << w << " grain cells";
  }
}

TEST(GrainContrast, KeepsMostOfTheGrainAtTheDepthCamerasPixel) {
  // The 3D camera's pixel is 0.39 mm at its nominal depth, 0.55 mm on a face at 45 degrees: 0.6-0.8
  // of the 0.7 mm grain. It records most of it (an earlier model faded the grain out there, so the
  // two cameras saw different textures and the descriptor could not match them).
  EXPECT_GT(grainContrastFactor(0.39 / 0.7), 0.9);
  EXPECT_GT(grainContrastFactor(0.55 / 0.7), 0.85);
  // The MT camera's 0.09 mm pixel records it all.
  EXPECT_GT(grainContrastFactor(0.09 / 0.7), 0.99);
}

TEST(GrainContrast, FadesOutInsteadOfAliasingFarBeyondAPixel) {
  EXPECT_DOUBLE_EQ(grainContrastFactor(0.0), 1.0);
  EXPECT_DOUBLE_EQ(grainContrastFactor(3.0), 0.0);
  EXPECT_DOUBLE_EQ(grainContrastFactor(10.0), 0.0);
  double last = 1.0;
  for (double w = 0.1; w <= 3.0; w += 0.1) {
    const double f = grainContrastFactor(w);
    EXPECT_LE(f, last + 1e-12) << w;
    last = f;
  }
}

}  // namespace
