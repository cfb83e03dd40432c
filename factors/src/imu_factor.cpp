#include "sulvio/factors/imu_factor.hpp"

#include <Eigen/Cholesky>

#include "sulvio/core/assert.hpp"

namespace sulvio {

bool ImuFactor::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  const ImuPreintegration& pre = *pre_;
  const SE3 Ti = load_se3(params[0]);
  const Eigen::Map<const Vec3> vi(params[1]);
  const Eigen::Map<const Vec3> bg(params[2]);
  const Eigen::Map<const Vec3> ba(params[2] + 3);
  const SE3 Tj = load_se3(params[3]);
  const Eigen::Map<const Vec3> vj(params[4]);
  const double dt = pre.dt_s();
  const Mat3 Ri = Ti.rotation_matrix(), Rj = Tj.rotation_matrix();
  const Mat3 RiT = Ri.transpose();

  const Vec3 dbg = bg - pre.bias_gyro();
  const SO3 dR = pre.corrected_R(bg);
  const SO3 E = dR.inverse() * Ti.so3().inverse() * Tj.so3();
  const Vec3 rR = E.log();
  const Vec3 vel_term = vj - vi - g_ * dt;
  const Vec3 pos_term = Tj.translation() - Ti.translation() - vi * dt - 0.5 * g_ * dt * dt;
  Residual r(residual);
  r.segment<3>(0) = rR;
  r.segment<3>(3) = RiT * vel_term - pre.corrected_v(bg, ba);
  r.segment<3>(6) = RiT * pos_term - pre.corrected_p(bg, ba);
  if (!jacobians) return true;

  const Mat3 Jri = so3_right_jacobian_inv(rR);
  if (jacobians[0]) {
    Jacobian<0> J(jacobians[0]);
    J.setZero();
    J.block<3, 3>(0, 3) = -Jri * Rj.transpose() * Ri;
    J.block<3, 3>(3, 3) = hat(RiT * vel_term);
    J.block<3, 3>(6, 0) = -Mat3::Identity();
    J.block<3, 3>(6, 3) = hat(RiT * pos_term);
  }
  if (jacobians[1]) {
    Jacobian<1> J(jacobians[1]);
    J.setZero();
    J.block<3, 3>(3, 0) = -RiT;
    J.block<3, 3>(6, 0) = -RiT * dt;
  }
  if (jacobians[2]) {
    Jacobian<2> J(jacobians[2]);
    J.setZero();
    J.block<3, 3>(0, 0) = -Jri * E.matrix().transpose() * so3_right_jacobian(pre.d_R_d_bg() * dbg) * pre.d_R_d_bg();
    J.block<3, 3>(3, 0) = -pre.d_v_d_bg();
    J.block<3, 3>(3, 3) = -pre.d_v_d_ba();
    J.block<3, 3>(6, 0) = -pre.d_p_d_bg();
    J.block<3, 3>(6, 3) = -pre.d_p_d_ba();
  }
  if (jacobians[3]) {
    Jacobian<3> J(jacobians[3]);
    J.setZero();
    J.block<3, 3>(0, 3) = Jri;
    J.block<3, 3>(6, 0) = RiT * Rj;
  }
  if (jacobians[4]) {
    Jacobian<4> J(jacobians[4]);
    J.setZero();
    J.block<3, 3>(3, 0) = RiT;
  }
  return true;
}

bool BiasRandomWalkFactor::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  Residual r(residual);
  r = Eigen::Map<const Vec6>(params[1]) - Eigen::Map<const Vec6>(params[0]);
  if (jacobians) {
    if (jacobians[0]) {
      Jacobian<0> J(jacobians[0]);
      J = -Mat6::Identity();
    }
    if (jacobians[1]) {
      Jacobian<1> J(jacobians[1]);
      J = Mat6::Identity();
    }
  }
  return true;
}

Eigen::Matrix<double, 6, 6> BiasRandomWalkFactor::covariance(const ImuNoise& noise, double dt_s) {
  Eigen::Matrix<double, 6, 6> c = Eigen::Matrix<double, 6, 6>::Zero();
  c.diagonal().head<3>().setConstant(noise.gyro_random_walk * noise.gyro_random_walk * dt_s);
  c.diagonal().tail<3>().setConstant(noise.accel_random_walk * noise.accel_random_walk * dt_s);
  return c;
}

Eigen::MatrixXd sqrt_information(const Eigen::MatrixXd& cov) {
  // cov = C C' (C lower) => cov^-1 = C^-T C^-1, so L = C^-1 (lower triangular). Factoring cov itself
  // fails on a zero pivot, where inverting first would let NaN through.
  const Eigen::LLT<Eigen::MatrixXd> llt(0.5 * (cov + cov.transpose()));
  SULVIO_ASSERT(llt.info() == Eigen::Success, "covariance must be symmetric positive definite");
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(cov.rows(), cov.cols());
  llt.matrixL().solveInPlace(L);
  SULVIO_ASSERT(L.allFinite(), "covariance must be symmetric positive definite");
  return L;
}

}  // namespace sulvio
