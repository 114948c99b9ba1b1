#include "mt_sensor.hpp"

#include <cmath>

#include "rng.hpp"

namespace billetmark::render::detail {
namespace {

inline float gaussFromHash(std::uint32_t h) {
  const int s = static_cast<int>((h & 255u) + ((h >> 8) & 255u) + ((h >> 16) & 255u) + (h >> 24));
  return static_cast<float>(s - 510) * 0.0067658f;  // 1 / sqrt(4 * (256^2 - 1) / 12)
}

// One pixel. Written so that the vectorizer takes the loop whole: no branches, sqrt of a value
// that is never negative (the file is compiled without errno for math).
template <typename T>
inline T pixel(float x, std::uint32_t i, const MtSensorParams& p) {
  x = x > p.uncovered_below ? x : 0.0f;
  x = x > 0.0f ? x : 0.0f;
  const float sigma = std::sqrt(p.shot * x + p.read_var_e2);
  const float e = x + sigma * gaussFromHash(hash32(i ^ p.noise_key));
  float dn = (e < p.full_well_e ? e : p.full_well_e) * p.dn_per_e + p.black_dn;
  dn = dn > 0.0f ? dn : 0.0f;
  dn = dn < p.max_dn ? dn : p.max_dn;
  return static_cast<T>(static_cast<int>(dn));
}

template <typename T>
inline void span(const float* src, T* dst, std::size_t first, std::size_t n, const MtSensorParams& p) {
  const std::uint32_t i0 = static_cast<std::uint32_t>(first);
  for (std::size_t j = 0; j < n; ++j) {
    dst[j] = pixel<T>(src[j], i0 + static_cast<std::uint32_t>(j), p);
  }
}

}  // namespace

// One build each for AVX-512 and AVX2 machines and one for the rest, chosen when the library
// loads; all do the same IEEE single-precision arithmetic (no FMA contraction), so the images
// are the same.
__attribute__((target_clones("avx512f", "avx2", "default"))) void mtSensorToMono8(const float* electrons, std::uint8_t* out,
                                                                     std::size_t first, std::size_t n,
                                                                     const MtSensorParams& p) {
  span(electrons + first, out + first, first, n, p);
}

__attribute__((target_clones("avx512f", "avx2", "default"))) void mtSensorToMono16(const float* electrons,
                                                                      std::uint16_t* out, std::size_t first,
                                                                      std::size_t n, const MtSensorParams& p) {
  span(electrons + first, out + first, first, n, p);
}

float mtNoiseAt(std::uint32_t key, std::uint32_t i) { return gaussFromHash(hash32(i ^ key)); }

}  // namespace billetmark::render::detail
