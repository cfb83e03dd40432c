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
  // Bias instability: x_k+1 = phi x_k + sigma sqrt(1 - phi^2) n, stationary from the first sample.
  const bool unstable = o.add_noise && (o.gyro_instability_rad_s > 0.0 || o.accel_instability_m_s2 > 0.0);
  const double phi = std::exp(-dt / o.instability_tau_s), drive = std::sqrt(1.0 - phi * phi);
  Rng rng_i(o.instability_seed);
  auto draw_i = [&] {
    Vec3 v;
    for (int i = 0; i < 3; ++i) v[i] = rng_i.normal();
    return v;
  };
  Vec3 xg = Vec3::Zero(), xa = Vec3::Zero();
  if (unstable) xg = o.gyro_instability_rad_s * draw_i(), xa = o.accel_instability_m_s2 * draw_i();
  const bool matrices = !o.gyro_matrix.isIdentity(0.0) || !o.accel_matrix.isIdentity(0.0);
  SynthesizedImu out;
  Vec3 bg = o.initial_bias_gyro, ba = o.initial_bias_accel;
  for (int64_t t = t0_ns; t <= t1_ns; t += period_ns) {
    const SplineTrajectory::State s = motion.evaluate(t);
    ImuSample m = motion.imu(t + o.time_offset_ns, o.gravity_w);
    m.t_ns = t;
    if (matrices) {
      m.gyro_rad_s = o.gyro_matrix * m.gyro_rad_s;
      m.accel_m_s2 = o.accel_matrix * m.accel_m_s2;
    }
    m.gyro_rad_s += bg + xg;
    m.accel_m_s2 += ba + xa;
    if (o.add_noise) {
      m.gyro_rad_s += sg * draw();
      m.accel_m_s2 += sa * draw();
    }
    out.samples.push_back(m);
    out.truth.push_back({t, s.T_w_b, s.v_w, bg + xg, ba + xa});
    if (unstable) {
      xg = phi * xg + o.gyro_instability_rad_s * drive * draw_i();
      xa = phi * xa + o.accel_instability_m_s2 * drive * draw_i();
    }
    if (o.add_noise) {
      bg += rg * draw();
      ba += ra * draw();
    }
  }
  return out;
}

}  // namespace sulvio::sim
