// Counter-based random numbers for the simulator: every draw is a pure function of (seed, stream,
// index), so images rendered by any number of threads, in any order, are the same bytes. SplitMix64
// finalizer (Steele, Lea, Flood, "Fast splittable pseudorandom number generators", OOPSLA 2014) as
// the mixing function; normal deviates by Box-Muller. No std:: distributions, whose output differs
// between standard libraries.
#pragma once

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

/// Two independent standard normal deviates from one counter value (Box-Muller).
inline void normal_pair(std::uint64_t counter, float* n0, float* n1) {
  const std::uint64_t h = mix64(counter);
  const float u1 = 1.0f - static_cast<float>(h >> 40) * 0x1.0p-24f;  // (0, 1]
  const float u2 = static_cast<float>(h & 0xffffffULL) * 0x1.0p-24f;
  const float r = std::sqrt(-2.0f * std::log(u1));
  const float a = 6.28318530718f * u2;
  *n0 = r * std::cos(a);
  *n1 = r * std::sin(a);
}

}  // namespace sulvio::sim
