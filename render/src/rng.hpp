#pragma once
// Counter-based random numbers: every value is a hash of (seed, stream, index), so any pixel,
// cell or item can be drawn in any order, by any thread, with the same result.

#include <cmath>
#include <cstdint>

namespace billetmark::render::detail {

/// SplitMix64's finalizer: a bijective 64-bit mix with full avalanche.
inline std::uint64_t mix64(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

/// Key of value `index` of stream `stream` under `seed`.
inline std::uint64_t streamKey(std::uint64_t seed, std::uint64_t stream) {
  return mix64(mix64(seed + 0x9E3779B97F4A7C15ull) ^ (stream * 0xD6E8FEB86659FD93ull));
}
inline std::uint64_t hashAt(std::uint64_t key, std::uint64_t index) {
  return mix64(key + index * 0x9E3779B97F4A7C15ull);
}

/// lowbias32: a bijective 32-bit integer hash with good avalanche (the shaders' hash32 too).
inline std::uint32_t hash32(std::uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352du;
  x ^= x >> 15;
  x *= 0x846ca68bu;
  x ^= x >> 16;
  return x;
}

/// A 32-bit value for shader uniforms.
inline std::uint32_t seed32(std::uint64_t x) { return static_cast<std::uint32_t>(mix64(x) >> 32); }

/// Uniform on [0, 1) from the top 53 bits.
inline double unitFromBits(std::uint64_t x) { return static_cast<double>(x >> 11) * 0x1.0p-53; }

/// A small sequential generator over a key (one per surface cell): SplitMix64.
class KeyedRng {
 public:
  explicit KeyedRng(std::uint64_t key) : state_(key) {}
  std::uint64_t next() { return mix64(state_ += 0x9E3779B97F4A7C15ull); }
  double uniform() { return unitFromBits(next()); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  /// Poisson count by inversion (fine for the small means of surface cells).
  int poisson(double mean) {
    if (!(mean > 0.0)) return 0;
    const double limit = std::exp(-mean);
    double prod = uniform();
    int n = 0;
    while (prod > limit && n < 100000) {
      prod *= uniform();
      ++n;
    }
    return n;
  }

 private:
  std::uint64_t state_;
};

/// Standard normal quantiles, tabulated: 2^14 intervals, linear interpolation with 16 more bits.
/// Tails are cut at about 4.0 sigma (variance 0.9995). Built once, deterministically.
class GaussianTable {
 public:
  static const GaussianTable& instance();
  /// A standard normal value from 32 random bits.
  float operator()(std::uint32_t bits) const {
    const std::uint32_t i = bits >> 18;
    const float f = static_cast<float>((bits >> 2) & 0xFFFFu) * (1.0f / 65536.0f);
    return table_[i] + f * (table_[i + 1] - table_[i]);
  }

 private:
  GaussianTable();
  static constexpr int kSize = 1 << 14;
  float table_[kSize + 1];
};

}  // namespace billetmark::render::detail
