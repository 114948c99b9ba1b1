#pragma once
// The MT camera's sensor model, applied to the rendered irradiance: shot and read noise on the
// whole signal (the shaders render it noise-free), full-well clipping, gain, black level and
// quantization. Internal to render/.

#include <cstddef>
#include <cstdint>

namespace billetmark::render::detail {

struct MtSensorParams {
  float full_well_e = 0.0f;  ///< signal clipped here, e-
  float dn_per_e = 0.0f;     ///< gain, DN per e-
  float black_dn = 0.0f;     ///< black level, DN, plus 0.5 (truncation rounds)
  float max_dn = 0.0f;       ///< 2^bits - 1
  float shot = 0.0f;         ///< 1: shot noise (variance = signal in e-), 0: none
  float read_var_e2 = 0.0f;  ///< read noise variance, e^2
  float uncovered_below = 0.0f;  ///< a pixel below this value saw nothing drawn: dark signal only
  std::uint32_t noise_key = 0;   ///< this frame's noise stream
};

/// Pixels [first, first + n) of the frame: `electrons` in, digital numbers out. Pixel i's noise
/// depends on (noise_key, i) only, so rows may be split among threads in any way.
void mtSensorToMono8(const float* electrons, std::uint8_t* out, std::size_t first, std::size_t n,
                     const MtSensorParams& p);
void mtSensorToMono16(const float* electrons, std::uint16_t* out, std::size_t first, std::size_t n,
                      const MtSensorParams& p);

/// The near-Gaussian of pixel i (unit variance, tails cut at 3.46 sigma: the sum of four uniform
/// bytes of a 32-bit hash), for tests.
float mtNoiseAt(std::uint32_t key, std::uint32_t i);

}  // namespace billetmark::render::detail
