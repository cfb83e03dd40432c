#include "sulvio/factors/imu_preintegration.hpp"

#include <algorithm>

#include "sulvio/core/assert.hpp"

namespace sulvio {

ImuPreintegration::ImuPreintegration(const Vec3& b_g, const Vec3& b_a, const ImuNoise& noise)
    : noise_(noise), bg_(b_g), ba_(b_a) {}

void ImuPreintegration::reset() {
  dt_ = 0.0;
  dR_ = SO3();
  dv_.setZero();
  dp_.setZero();
  cov_.setZero();
  dR_dbg_.setZero();
  dv_dbg_.setZero();
  dv_dba_.setZero();
  dp_dbg_.setZero();
  dp_dba_.setZero();
}

void ImuPreintegration::integrate(double dt_s, const Vec3& gyro0, const Vec3& accel0, const Vec3& gyro1, const Vec3& accel1) {
  SULVIO_ASSERT(dt_s > 0.0 && std::isfinite(dt_s), "IMU step must have a positive duration");
  steps_.push_back({dt_s, gyro0, accel0, gyro1, accel1});
  propagate(steps_.back());
}

void ImuPreintegration::propagate(const Step& s) {
  const double dt = s.dt;
  const Vec3 w = 0.5 * (s.w0 + s.w1) - bg_;
  const Vec3 a = 0.5 * (s.a0 + s.a1) - ba_;
  const SO3 dRk = SO3::exp(w * dt);
  const SO3 Rh = SO3::exp(0.5 * w * dt);
  const Mat3 R_mid = (dR_ * Rh).matrix();
  const Mat3 Jr = so3_right_jacobian(w * dt);
  const Mat3 Jr_h = so3_right_jacobian(0.5 * w * dt);
  const Mat3 A_hat = hat(a);
  const Mat3 Rh_t = Rh.matrix().transpose();

  // Bias Jacobians (use the values of step k on the right-hand sides).
  const Mat3 K = Rh_t * dR_dbg_ - 0.5 * dt * Jr_h;
  dp_dbg_ += dv_dbg_ * dt - 0.5 * R_mid * A_hat * K * dt * dt;
  dp_dba_ += dv_dba_ * dt - 0.5 * R_mid * dt * dt;
  dv_dbg_ += -R_mid * A_hat * K * dt;
  dv_dba_ += -R_mid * dt;
  dR_dbg_ = dRk.matrix().transpose() * dR_dbg_ - Jr * dt;

  // Covariance.
  Mat9 A = Mat9::Identity();
  A.block<3, 3>(0, 0) = dRk.matrix().transpose();
  A.block<3, 3>(3, 0) = -R_mid * A_hat * Rh_t * dt;
  A.block<3, 3>(6, 0) = -0.5 * R_mid * A_hat * Rh_t * dt * dt;
  A.block<3, 3>(6, 3) = Mat3::Identity() * dt;
  Eigen::Matrix<double, 9, 6> B = Eigen::Matrix<double, 9, 6>::Zero();
  B.block<3, 3>(0, 0) = Jr * dt;
  // Gyro noise also turns dR_mid = dR_k Exp(w_m dt / 2), hence the mid-step acceleration.
  B.block<3, 3>(3, 0) = -0.5 * R_mid * A_hat * Jr_h * dt * dt;
  B.block<3, 3>(6, 0) = -0.25 * R_mid * A_hat * Jr_h * dt * dt * dt;
  B.block<3, 3>(3, 3) = R_mid * dt;
  B.block<3, 3>(6, 3) = 0.5 * R_mid * dt * dt;
  Eigen::Matrix<double, 6, 1> q;
  const double sg2 = noise_.gyro_noise_density * noise_.gyro_noise_density / dt;
  const double sa2 = noise_.accel_noise_density * noise_.accel_noise_density / dt;
  q << sg2, sg2, sg2, sa2, sa2, sa2;
  cov_ = A * cov_ * A.transpose() + B * q.asDiagonal() * B.transpose();

  // Deltas.
  const Vec3 acc = R_mid * a;
  dp_ += dv_ * dt + 0.5 * acc * dt * dt;
  dv_ += acc * dt;
  dR_ = dR_ * dRk;
  dt_ += dt;
}

void ImuPreintegration::reintegrate(const Vec3& b_g, const Vec3& b_a) {
  bg_ = b_g;
  ba_ = b_a;
  reset();
  for (const Step& s : steps_) propagate(s);
}

bool ImuPreintegration::needs_reintegration(const Vec3& b_g, const Vec3& b_a, double gyro_threshold, double accel_threshold) const {
  return (b_g - bg_).norm() > gyro_threshold || (b_a - ba_).norm() > accel_threshold;
}

ImuPreintegration ImuPreintegration::integrate_window(const std::vector<ImuSample>& samples, int64_t t0_ns, int64_t t1_ns,
                                                      const Vec3& b_g, const Vec3& b_a, const ImuNoise& noise) {
  SULVIO_ASSERT(t1_ns > t0_ns, "empty IMU window");
  SULVIO_ASSERT(!samples.empty() && samples.front().t_ns <= t0_ns && samples.back().t_ns >= t1_ns,
                "IMU samples do not cover the window");
  auto at = [&](int64_t t) {
    const auto it = std::lower_bound(samples.begin(), samples.end(), t, [](const ImuSample& s, int64_t x) { return s.t_ns < x; });
    if (it->t_ns == t) return *it;
    const ImuSample& b = *it;
    const ImuSample& a = *(it - 1);
    const double u = static_cast<double>(t - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
    ImuSample s;
    s.t_ns = t;
    s.gyro_rad_s = (1.0 - u) * a.gyro_rad_s + u * b.gyro_rad_s;
    s.accel_m_s2 = (1.0 - u) * a.accel_m_s2 + u * b.accel_m_s2;
    return s;
  };
  ImuPreintegration pre(b_g, b_a, noise);
  ImuSample prev = at(t0_ns);
  auto it = std::upper_bound(samples.begin(), samples.end(), t0_ns, [](int64_t x, const ImuSample& s) { return x < s.t_ns; });
  for (; it != samples.end() && it->t_ns < t1_ns; ++it) {
    if (it->t_ns == prev.t_ns) continue;  // a repeated stamp adds no time
    pre.integrate(static_cast<double>(it->t_ns - prev.t_ns) * 1e-9, prev.gyro_rad_s, prev.accel_m_s2, it->gyro_rad_s, it->accel_m_s2);
    prev = *it;
  }
  const ImuSample last = at(t1_ns);
  pre.integrate(static_cast<double>(t1_ns - prev.t_ns) * 1e-9, prev.gyro_rad_s, prev.accel_m_s2, last.gyro_rad_s, last.accel_m_s2);
  return pre;
}

}  // namespace sulvio
