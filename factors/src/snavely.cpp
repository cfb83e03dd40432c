#include "sulvio/factors/snavely.hpp"

namespace sulvio {

bool SnavelyFactor::project(const double* camera, const double* point, Eigen::Vector2d* uv) {
  const Vec3 w(camera[0], camera[1], camera[2]);
  const Vec3 P = SO3::exp(w) * Vec3(point[0], point[1], point[2]) + Vec3(camera[3], camera[4], camera[5]);
  if (!(std::abs(P.z()) > 1e-12)) return false;
  const Eigen::Vector2d p(-P.x() / P.z(), -P.y() / P.z());
  const double r2 = p.squaredNorm();
  const double d = 1.0 + r2 * (camera[7] + camera[8] * r2);
  *uv = camera[6] * d * p;
  return true;
}

bool SnavelyFactor::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  const double* c = params[0];
  const Vec3 X(params[1][0], params[1][1], params[1][2]);
  const Vec3 w(c[0], c[1], c[2]);
  const Mat3 R = SO3::exp(w).matrix();
  const Vec3 P = R * X + Vec3(c[3], c[4], c[5]);
  if (!(std::abs(P.z()) > 1e-12)) return false;
  const double iz = 1.0 / P.z();
  const Eigen::Vector2d p(-P.x() * iz, -P.y() * iz);
  const double f = c[6], k1 = c[7], k2 = c[8];
  const double r2 = p.squaredNorm();
  const double d = 1.0 + r2 * (k1 + k2 * r2);
  Residual r(residual);
  r = f * d * p - uv_;
  if (!jacobians || (!jacobians[0] && !jacobians[1])) return true;

  // dr/dP = dr/dp dp/dP
  Eigen::Matrix2d dr_dp = (f * d) * Eigen::Matrix2d::Identity() + (2.0 * f * (k1 + 2.0 * k2 * r2)) * p * p.transpose();
  Eigen::Matrix<double, 2, 3> dp_dP;
  dp_dP << -iz, 0.0, P.x() * iz * iz, 0.0, -iz, P.y() * iz * iz;
  const Eigen::Matrix<double, 2, 3> dr_dP = dr_dp * dp_dP;
  if (jacobians[0]) {
    Jacobian<0> J(jacobians[0]);
    J.block<2, 3>(0, 0).noalias() = -dr_dP * R * hat(X) * so3_right_jacobian(w);
    J.block<2, 3>(0, 3) = dr_dP;
    J.col(6) = d * p;
    J.col(7) = (f * r2) * p;
    J.col(8) = (f * r2 * r2) * p;
  }
  if (jacobians[1]) Jacobian<1>(jacobians[1]).noalias() = dr_dP * R;
  return true;
}

}  // namespace sulvio
