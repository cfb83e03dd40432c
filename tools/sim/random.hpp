// Counter-based random numbers for the simulator: every draw is a pure function of (seed, stream,
// index), so images rendered by any number of threads, in any order, are the same bytes. SplitMix64
// finalizer (Steele, Lea, Flood, "Fast splittable pseudorandom number generators", OOPSLA 2014) as
// the mixing function; normal deviates by Box-Muller (Rng) or an inverse-CDF table (normal4). No
// std:: distributions, whose output differs between standard libraries.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>

namespace sulvio::sim {

inline std::uint64_t mix64(std::uint64_t z) {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

inline std::uint64_t hash_combine(std::uint64_t a, std::uint64_t b) { return mix64(a ^ mix64(b)); }

/// Uniform in [0, 1) from the top 53 bits.
inline double to_unit(std::uint64_t h) { return static_cast<double>(h >> 11) * 0x1.0p-53; }

/// A sequential generator over the same mixing function (for scene and texture generation).
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(mix64(seed)) {}
  std::uint64_t next() { return mix64(state_++); }
  double uniform() { return to_unit(next()); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  int integer(int lo, int hi_inclusive) {
    return lo + static_cast<int>(next() % static_cast<std::uint64_t>(hi_inclusive - lo + 1));
  }
  double normal() {
    const double u1 = 1.0 - uniform(), u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  }

 private:
  std::uint64_t state_;
};

/// Four standard normal deviates from one counter value, by table lookup of the inverse normal CDF
/// at 4096 equiprobable levels (12 bits each): 4x cheaper than Box-Muller, for the per-pixel sensor
/// noise. The tails are cut at +-3.5 sigma (probability 5e-4), which image noise does not miss.
inline void normal4(std::uint64_t counter, float out[4]) {
  static const std::array<float, 4096> table = [] {
    std::array<float, 4096> t{};
    for (std::size_t i = 0; i < t.size(); ++i) {
      const double p = (static_cast<double>(i) + 0.5) / static_cast<double>(t.size());
      double lo = -10.0, hi = 10.0;  // bisection on Phi(z) = erfc(-z / sqrt 2) / 2
      for (int k = 0; k < 80; ++k) {
        const double mid = 0.5 * (lo + hi);
        (0.5 * std::erfc(-mid / std::sqrt(2.0)) < p ? lo : hi) = mid;
      }
      t[i] = static_cast<float>(0.5 * (lo + hi));
    }
    return t;
  }();
  const std::uint64_t h = mix64(counter);
  for (int k = 0; k < 4; ++k) out[k] = table[(h >> (16 * k)) & 0xfff];
}

}  // namespace sulvio::sim
