#include "sim/imu_synthesis.hpp"

#include <cmath>

#include "sim/random.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::sim {

SynthesizedImu synthesize_imu(const SplineTrajectory& motion, int64_t t0_ns, int64_t t1_ns, const ImuSynthesisOptions& o) {
  SULVIO_ASSERT(o.rate_hz > 0.0 && t1_ns >= t0_ns, "bad IMU synthesis window");
  const int64_t period_ns = static_cast<int64_t>(std::llround(1e9 / o.rate_hz));
  const double dt = static_cast<double>(period_ns) * 1e-9;
  const double k = o.noise_scale;
  const double sg = k * o.noise.gyro_noise_density / std::sqrt(dt), sa = k * o.noise.accel_noise_density / std::sqrt(dt);
  const double rg = k * o.noise.gyro_random_walk * std::sqrt(dt), ra = k * o.noise.accel_random_walk * std::sqrt(dt);
  Rng rng(o.seed);  // not std::normal_distribution: its output differs between standard libraries
  auto draw = [&] {
    Vec3 v;
    for (int i = 0; i < 3; ++i) v[i] = rng.normal();
    return v;
  };
  SynthesizedImu out;
  Vec3 bg = o.initial_bias_gyro, ba = o.initial_bias_accel;
  for (int64_t t = t0_ns; t <= t1_ns; t += period_ns) {
    const SplineTrajectory::State s = motion.evaluate(t);
    ImuSample m = motion.imu(t, o.gravity_w);
    m.gyro_rad_s += bg;
    m.accel_m_s2 += ba;
    if (o.add_noise) {
      m.gyro_rad_s += sg * draw();
      m.accel_m_s2 += sa * draw();
    }
    out.samples.push_back(m);
    out.truth.push_back({t, s.T_w_b, s.v_w, bg, ba});
    if (o.add_noise) {
      bg += rg * draw();
      ba += ra * draw();
    }
  }
  return out;
}

}  // namespace sulvio::sim
