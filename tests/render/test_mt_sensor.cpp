// The MT camera's sensor model (render/src/mt_sensor.cpp): noise on the whole signal,
// saturation, gain, black level and quantization, pixel by pixel.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <vector>

#include "mt_sensor.hpp"

namespace {

using billetmark::render::detail::MtSensorParams;
using billetmark::render::detail::mtNoiseAt;
using billetmark::render::detail::mtSensorToMono16;
using billetmark::render::detail::mtSensorToMono8;

MtSensorParams quietSensor(int bits) {
  MtSensorParams p;
  p.full_well_e = 10000.0f;
  p.max_dn = static_cast<float>((1 << bits) - 1);
  p.dn_per_e = p.max_dn / p.full_well_e;
  p.black_dn = 4.5f;  // 4 DN, plus the 0.5 that makes truncation round
  p.uncovered_below = -0.5e9f;
  p.noise_key = 0x1234567u;
  return p;
}

struct Moments {
  double mean = 0.0;
  double sd = 0.0;
};
template <typename T>
Moments moments(const std::vector<T>& v) {
  double s = 0.0, s2 = 0.0;
  for (const T x : v) {
    s += x;
    s2 += static_cast<double>(x) * x;
  }
  const double n = static_cast<double>(v.size());
  return {s / n, std::sqrt(std::max(0.0, s2 / n - (s / n) * (s / n)))};
}

TEST(MtSensor, NoiseIsZeroMeanUnitVarianceAndBounded) {
  double s = 0.0, s2 = 0.0, lo = 0.0, hi = 0.0;
  const int n = 1 << 20;
  for (int i = 0; i < n; ++i) {
    const double g = mtNoiseAt(77u, static_cast<std::uint32_t>(i));
    s += g;
    s2 += g * g;
    lo = std::min(lo, g);
    hi = std::max(hi, g);
  }
  EXPECT_NEAR(s / n, 0.0, 0.005);
  EXPECT_NEAR(s2 / n, 1.0, 0.01);
  EXPECT_GE(lo, -3.47);
  EXPECT_LE(hi, 3.47);
  EXPECT_LT(lo, -3.0);  // the tails are there
  EXPECT_GT(hi, 3.0);
  // Another key gives another stream.
  int same = 0;
  for (int i = 0; i < 1000; ++i) same += mtNoiseAt(77u, i) == mtNoiseAt(78u, i);
  EXPECT_LT(same, 50);
}

TEST(MtSensor, WithoutNoiseItQuantizesClipsAndLeavesUncoveredPixelsDark) {
  const MtSensorParams p = quietSensor(8);
  // 0 e-, 1000 e- (25.5 DN + 4), the full well, beyond it, a pixel where nothing was drawn.
  const std::vector<float> e = {0.0f, 1000.0f, 10000.0f, 50000.0f, -1.0e9f, -3.0f};
  std::vector<std::uint8_t> out(e.size());
  mtSensorToMono8(e.data(), out.data(), 0, e.size(), p);
  EXPECT_EQ(out[0], 4);
  EXPECT_EQ(out[1], 30);  // 1000 * 255 / 10000 = 25.5, + 4 + 0.5 = 30.0
  EXPECT_EQ(out[2], 255);
  EXPECT_EQ(out[3], 255);
  EXPECT_EQ(out[4], 4);
  EXPECT_EQ(out[5], 4);  // a small negative value (rounding of the blend) is no signal
  MtSensorParams p12 = quietSensor(12);
  std::vector<std::uint16_t> out16(e.size());
  mtSensorToMono16(e.data(), out16.data(), 0, e.size(), p12);
  EXPECT_EQ(out16[1], 414);  // 1000 * 4095 / 10000 = 409.5, + 4 + 0.5 = 414.0
  EXPECT_EQ(out16[3], 4095);
}

TEST(MtSensor, ShotAndReadNoiseAddInVariance) {
  MtSensorParams p = quietSensor(12);
  p.dn_per_e = 0.5f;
  p.full_well_e = 1.0e6f;
  p.max_dn = 65535.0f;
  p.black_dn = 100.5f;
  const std::size_t n = 200000;
  auto spread = [&](float signal_e, float shot, float read_var) {
    MtSensorParams q = p;
    q.shot = shot;
    q.read_var_e2 = read_var;
    const std::vector<float> e(n, signal_e);
    std::vector<std::uint16_t> out(n);
    mtSensorToMono16(e.data(), out.data(), 0, n, q);
    return moments(out);
  };
  // Read noise alone: 20 e- rms = 10 DN (quantization adds 1/12 DN^2).
  const Moments r = spread(0.0f, 0.0f, 400.0f);
  EXPECT_NEAR(r.mean, 100.0, 0.1);
  EXPECT_NEAR(r.sd, std::sqrt(100.0 + 1.0 / 12.0), 0.1);
  // Shot noise alone on 3600 e-: 60 e- = 30 DN.
  const Moments s = spread(3600.0f, 1.0f, 0.0f);
  EXPECT_NEAR(s.mean, 100.0 + 1800.0, 0.3);
  EXPECT_NEAR(s.sd, 30.0, 0.3);
  // Both: 3600 + 400 e^2 -> sqrt(4000) e- = 31.6 DN.
  const Moments b = spread(3600.0f, 1.0f, 400.0f);
  EXPECT_NEAR(b.sd, 0.5 * std::sqrt(4000.0), 0.3);
  // A pixel where nothing was drawn gets the read noise only.
  const Moments d = spread(-1.0e9f, 1.0f, 400.0f);
  EXPECT_NEAR(d.mean, 100.0, 0.1);
  EXPECT_NEAR(d.sd, std::sqrt(100.0 + 1.0 / 12.0), 0.1);
}

TEST(MtSensor, APixelsValueDependsOnItsIndexNotOnHowTheFrameIsSplit) {
  MtSensorParams p = quietSensor(8);
  p.shot = 1.0f;
  p.read_var_e2 = 100.0f;
  std::vector<float> e(10007);
  for (std::size_t i = 0; i < e.size(); ++i) e[i] = static_cast<float>((i * 37) % 9000);
  std::vector<std::uint8_t> whole(e.size()), parts(e.size());
  mtSensorToMono8(e.data(), whole.data(), 0, e.size(), p);
  // Uneven pieces, in reverse order.
  const std::size_t cuts[] = {0, 3, 1000, 1001, 5003, e.size()};
  for (int k = 4; k >= 0; --k) mtSensorToMono8(e.data(), parts.data(), cuts[k], cuts[k + 1] - cuts[k], p);
  EXPECT_EQ(whole, parts);
  // Another frame's key gives other noise.
  MtSensorParams other = p;
  other.noise_key ^= 1u;
  std::vector<std::uint8_t> next(e.size());
  mtSensorToMono8(e.data(), next.data(), 0, e.size(), other);
  EXPECT_NE(whole, next);
}

}  // namespace
