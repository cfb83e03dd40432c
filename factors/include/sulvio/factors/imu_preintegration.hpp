// On-manifold IMU preintegration (Forster, Carlone, Dellaert, Scaramuzza, "On-Manifold Preintegration
// for Real-Time Visual-Inertial Odometry", IEEE T-RO 33(1), 2017), with midpoint integration.
//
// Deltas in the body frame of state i, from bias-corrected measurements w = w~ - b_g, a = a~ - b_a
// (eq. 33, here per step k with the midpoint of the two samples of the step, w_m and a_m):
//   dR_k+1 = dR_k Exp(w_m dt)
//   dv_k+1 = dv_k + dR_mid a_m dt                  dR_mid = dR_k Exp(w_m dt / 2)
//   dp_k+1 = dp_k + dv_k dt + 1/2 dR_mid a_m dt^2
// Rotating the mid-step acceleration with dR_mid, not dR_k, keeps the error of a step O(dt^3).
//
// Covariance of the error state [dtheta; dv; dp] (right perturbation dR = dR^ Exp(dtheta); eq. 62-63
// with the midpoint rotation), noise discretized from the densities as sigma_d = sigma / sqrt(dt):
//   Sigma_k+1 = A Sigma_k A' + B diag(sigma_g^2 / dt I, sigma_a^2 / dt I) B'
//   A = [Exp(w_m dt)'                       0     0]   B = [Jr(w_m dt) dt                          0                ]
//       [-dR_mid [a_m]x Exp(w_m dt/2)' dt   I     0]       [-1/2 dR_mid [a_m]x Jr(w_m dt/2) dt^2    dR_mid dt        ]
//       [-1/2 dR_mid [a_m]x Exp(w_m dt/2)' dt^2  I dt  I]  [-1/4 dR_mid [a_m]x Jr(w_m dt/2) dt^3    1/2 dR_mid dt^2  ]
//
// Bias Jacobians (appendix B, same recursion with dR_mid): with J = d dR / d b_g and
// K = Exp(w_m dt/2)' J - Jr(w_m dt/2) dt/2 (the Jacobian of dR_mid):
//   J_k+1 = Exp(w_m dt)' J_k - Jr(w_m dt) dt
//   dv/dbg += -dR_mid [a_m]x K dt,       dv/dba += -dR_mid dt
//   dp/dbg += dv/dbg dt - 1/2 dR_mid [a_m]x K dt^2,   dp/dba += dv/dba dt - 1/2 dR_mid dt^2
// First-order bias correction (eq. 44): dR(b) = dR^ Exp(J db_g), dv(b) = dv^ + dv/dbg db_g + dv/dba db_a,
// likewise dp. When the bias moves farther than a threshold from the linearization point, the caller
// re-integrates (reintegrate()); the solver layer never does this by itself.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "sulvio/core/sensors.hpp"

namespace sulvio {

using Mat9 = Eigen::Matrix<double, 9, 9>;
using Vec9 = Eigen::Matrix<double, 9, 1>;

class ImuPreintegration {
 public:
  /// Start an empty preintegration at the linearization biases b_g (rad/s) and b_a (m/s^2).
  ImuPreintegration(const Vec3& b_g, const Vec3& b_a, const ImuNoise& noise);

  /// Integrate the samples covering [t0_ns, t1_ns]; samples are interpolated linearly at both ends,
  /// so the window need not fall on sample stamps. Contract: samples sorted, covering the window.
  static ImuPreintegration integrate_window(const std::vector<ImuSample>& samples, int64_t t0_ns, int64_t t1_ns,
                                            const Vec3& b_g, const Vec3& b_a, const ImuNoise& noise);

  /// One step of dt_s seconds between two raw samples (start and end of the step).
  void integrate(double dt_s, const Vec3& gyro0, const Vec3& accel0, const Vec3& gyro1, const Vec3& accel1);

  /// Re-integrate all steps at new linearization biases.
  void reintegrate(const Vec3& b_g, const Vec3& b_a);
  /// True if (b_g, b_a) is farther than the thresholds from the linearization biases.
  bool needs_reintegration(const Vec3& b_g, const Vec3& b_a, double gyro_threshold = 1e-3, double accel_threshold = 1e-2) const;

  double dt_s() const { return dt_; }
  const SO3& delta_R() const { return dR_; }
  const Vec3& delta_v() const { return dv_; }
  const Vec3& delta_p() const { return dp_; }
  /// Covariance of [dtheta; dv; dp].
  const Mat9& covariance() const { return cov_; }
  const Vec3& bias_gyro() const { return bg_; }
  const Vec3& bias_accel() const { return ba_; }

  const Mat3& d_R_d_bg() const { return dR_dbg_; }
  const Mat3& d_v_d_bg() const { return dv_dbg_; }
  const Mat3& d_v_d_ba() const { return dv_dba_; }
  const Mat3& d_p_d_bg() const { return dp_dbg_; }
  const Mat3& d_p_d_ba() const { return dp_dba_; }

  /// Deltas corrected to first order for biases (b_g, b_a).
  SO3 corrected_R(const Vec3& b_g) const { return dR_ * SO3::exp(dR_dbg_ * (b_g - bg_)); }
  Vec3 corrected_v(const Vec3& b_g, const Vec3& b_a) const { return dv_ + dv_dbg_ * (b_g - bg_) + dv_dba_ * (b_a - ba_); }
  Vec3 corrected_p(const Vec3& b_g, const Vec3& b_a) const { return dp_ + dp_dbg_ * (b_g - bg_) + dp_dba_ * (b_a - ba_); }

  /// One integrated step: its duration and the raw samples at both ends. Integrating the same steps
  /// from the same biases and noise reproduces the preintegration bit for bit.
  struct Step {
    double dt;
    Vec3 w0, a0, w1, a1;
  };
  const std::vector<Step>& steps() const { return steps_; }
  const ImuNoise& noise() const { return noise_; }

 private:
  void reset();
  void propagate(const Step& s);

  ImuNoise noise_;
  Vec3 bg_, ba_;
  std::vector<Step> steps_;
  double dt_ = 0.0;
  SO3 dR_;
  Vec3 dv_ = Vec3::Zero(), dp_ = Vec3::Zero();
  Mat9 cov_ = Mat9::Zero();
  Mat3 dR_dbg_ = Mat3::Zero(), dv_dbg_ = Mat3::Zero(), dv_dba_ = Mat3::Zero(), dp_dbg_ = Mat3::Zero(), dp_dba_ = Mat3::Zero();
};

}  // namespace sulvio
