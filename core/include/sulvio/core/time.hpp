// Time: int64 nanoseconds as EuRoC stores them (t_ns), durations in seconds as double (dt_s).
#pragma once

#include <cstdint>

namespace sulvio {

inline constexpr int64_t kNsPerSecond = 1'000'000'000LL;

inline constexpr double ns_to_s(int64_t t_ns) { return static_cast<double>(t_ns) * 1e-9; }
/// Duration between two stamps in seconds, computed in integers first (no precision loss at 1.4e18).
inline constexpr double dt_s(int64_t t0_ns, int64_t t1_ns) { return static_cast<double>(t1_ns - t0_ns) * 1e-9; }
inline int64_t s_to_ns(double t_s) { return static_cast<int64_t>(t_s * 1e9 + (t_s >= 0 ? 0.5 : -0.5)); }

}  // namespace sulvio
