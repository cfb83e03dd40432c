// IMU factor between two states and the bias random-walk factor (Forster et al., T-RO 2017, eq. 45
// for the residuals, appendix for the Jacobians; here with the SE3 right retraction of the solver).
//
// Variables: T_w_bi (SE3), v_w_i (R^3), bias_i = [b_g; b_a] (R^6), T_w_bj (SE3), v_w_j (R^3).
// Residual [r_R; r_v; r_p] (order of ImuPreintegration::covariance()), g_w the gravity vector:
//   r_R = Log(dR(b_g)' R_i' R_j)
//   r_v = R_i' (v_j - v_i - g_w dt) - dv(b_g, b_a)
//   r_p = R_i' (p_j - p_i - v_i dt - 1/2 g_w dt^2) - dp(b_g, b_a)
// with the first-order bias-corrected deltas. Jacobians (T Exp([rho; theta]) moves p by R rho):
//   r_R: d/dtheta_i = -Jr^-1(r_R) R_j' R_i, d/dtheta_j = Jr^-1(r_R),
//        d/db_g = -Jr^-1(r_R) Exp(r_R)' Jr(J db_g) J        (J = d dR / d b_g)
//   r_v: d/dtheta_i = [R_i'(v_j - v_i - g dt)]x, d/dv_i = -R_i', d/dv_j = R_i', d/db = -(dv/db)
//   r_p: d/drho_i = -I, d/dtheta_i = [R_i'(p_j - p_i - v_i dt - g dt^2/2)]x, d/drho_j = R_i' R_j,
//        d/dv_i = -R_i' dt, d/db = -(dp/db)
#pragma once

#include <memory>

#include "sulvio/core/factor.hpp"
#include "sulvio/factors/imu_preintegration.hpp"

namespace sulvio {

/// Gravity of the world frame: 9.81 m/s^2 along -z unless configured.
inline Vec3 default_gravity() { return Vec3(0.0, 0.0, -9.81); }

class ImuFactor final : public SizedFactor<9, 6, 3, 6, 6, 3> {
 public:
  /// The preintegration is read-only here. When the bias estimate leaves the linearization point
  /// (ImuPreintegration::needs_reintegration), the caller re-integrates a copy between solves and
  /// builds a new factor with a new sqrt-information from its covariance; never during a solve, since
  /// evaluate() runs on several threads.
  explicit ImuFactor(std::shared_ptr<const ImuPreintegration> pre, const Vec3& gravity_w = default_gravity())
      : pre_(std::move(pre)), g_(gravity_w) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override;
  const ImuPreintegration& preintegration() const { return *pre_; }
  const Vec3& gravity() const { return g_; }

 private:
  std::shared_ptr<const ImuPreintegration> pre_;
  Vec3 g_;
};

/// r = bias_j - bias_i over [b_g; b_a].
class BiasRandomWalkFactor final : public SizedFactor<6, 6, 6> {
 public:
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override;
  /// Covariance of the bias change over dt_s: diag(sigma_bg^2 dt I, sigma_ba^2 dt I) from the
  /// random-walk densities.
  static Eigen::Matrix<double, 6, 6> covariance(const ImuNoise& noise, double dt_s);
};

/// Lower-triangular L with L' L = cov^-1 (L = C^-1 for cov = C C'), the square-root information the
/// solver whitens with. Contract: cov symmetric positive definite (a zero or NaN pivot aborts).
Eigen::MatrixXd sqrt_information(const Eigen::MatrixXd& cov);

}  // namespace sulvio
