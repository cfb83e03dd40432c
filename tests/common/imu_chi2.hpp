// The IMU factor's residual between two known states, whitened by the preintegrated covariance:
// chi2 with 9 degrees of freedom when the model and the states are right (issue 5's check, on real
// and on simulated IMU data).
#pragma once

#include <Eigen/Cholesky>
#include <memory>
#include <vector>

#include "sulvio/core/factor.hpp"
#include "sulvio/core/sensors.hpp"
#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/factors/imu_preintegration.hpp"

namespace sulvio::test {

/// Preintegrate `imu` over [a.t_ns, b.t_ns] at a's biases and return r' Sigma^-1 r at the states a, b.
inline double imu_chi2(const std::vector<ImuSample>& imu, const GroundTruthState& a, const GroundTruthState& b, const ImuNoise& noise,
                       const Vec3& gravity_w = default_gravity()) {
  auto pre = std::make_shared<ImuPreintegration>(ImuPreintegration::integrate_window(imu, a.t_ns, b.t_ns, a.b_g, a.b_a, noise));
  const ImuFactor f(pre, gravity_w);
  double Ti[7], Tj[7];
  store_se3(a.T_w_b, Ti);
  store_se3(b.T_w_b, Tj);
  Vec6 bias;
  bias << a.b_g, a.b_a;
  const double* p[5] = {Ti, a.v_w.data(), bias.data(), Tj, b.v_w.data()};
  Vec9 r;
  if (!f.evaluate(p, r.data(), nullptr)) return -1.0;
  return r.dot(pre->covariance().ldlt().solve(r));
}

}  // namespace sulvio::test
