#pragma once
// Deterministic random streams of the twin: std::mt19937_64 (fully specified by the standard)
// with our own distributions, so a seed gives the same draws with any standard library. Each
// quantity draws from its own stream (streamSeed(seed, id)), so switching one perturbation on
// does not change another's realisation.

#include <cmath>
#include <cstdint>
#include <random>

namespace billetmark::sim::detail {

inline std::uint64_t splitMix64(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

/// Seed of stream `id` (and sub-index) under the twin's seed.
inline std::uint64_t streamSeed(std::uint64_t seed, std::uint64_t id, std::uint64_t index = 0) {
  return splitMix64(splitMix64(splitMix64(seed) ^ (id * 0xD6E8FEB86659FD93ull)) ^ index);
}

class RandomStream {
 public:
  explicit RandomStream(std::uint64_t seed = 0) : rng_(seed) {}
  /// Uniform on [0, 1) with 53 random bits.
  double uniform() { return static_cast<double>(rng_() >> 11) * 0x1.0p-53; }
  /// Standard normal, Marsaglia's polar method (pairs, the second cached).
  double gaussian() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double x = 0.0, y = 0.0, s = 0.0;
    do {
      x = 2.0 * uniform() - 1.0;
      y = 2.0 * uniform() - 1.0;
      s = x * x + y * y;
    } while (s >= 1.0 || s == 0.0);
    const double f = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = y * f;
    has_spare_ = true;
    return x * f;
  }

 private:
  std::mt19937_64 rng_;
  double spare_ = 0.0;
  bool has_spare_ = false;
};

/// Ornstein-Uhlenbeck process with stationary standard deviation sigma, advanced exactly over
/// an interval of `dx` correlation-lengths (time or distance): x <- rho x + sigma sqrt(1 - rho^2) n.
struct OrnsteinUhlenbeck {
  double value = 0.0;
  void start(double sigma, RandomStream& rng) { value = sigma * rng.gaussian(); }
  void advance(double sigma, double rho, RandomStream& rng) {
    value = rho * value + sigma * std::sqrt(1.0 - rho * rho) * rng.gaussian();
  }
};

}  // namespace billetmark::sim::detail
