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
  const bool need_jac = jacobians && (jacobians[0] || jacobians[1]);
  // Rodrigues' formula with the coefficients shared by R(w) and Jl(w):
  //   R = I + A W + B W^2,  Jl = I + B W + C W^2,  A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3.
  const double t2 = w.squaredNorm();
  const double t = std::sqrt(t2);
  double A, B, C;
  if (t < 1e-4) {
    A = 1.0 - t2 / 6.0;
    B = 0.5 - t2 / 24.0;
    C = 1.0 / 6.0 - t2 / 120.0;
  } else {
    const double s = std::sin(t), co = std::cos(t);
    A = s / t;
    B = (1.0 - co) / t2;
    C = (t - s) / (t2 * t);
  }
  const Mat3 W = hat(w);
  const Mat3 W2 = W * W;
  const Mat3 R = Mat3::Identity() + A * W + B * W2;
  const Vec3 RX = R * X;
  const Vec3 P = RX + Vec3(c[3], c[4], c[5]);
  if (!(std::abs(P.z()) > 1e-12)) return false;
  const double iz = 1.0 / P.z();
  const Eigen::Vector2d p(-P.x() * iz, -P.y() * iz);
  const double f = c[6], k1 = c[7], k2 = c[8];
  const double r2 = p.squaredNorm();
  const double d = 1.0 + r2 * (k1 + k2 * r2);
  Residual r(residual);
  r = f * d * p - uv_;
  if (!need_jac) return true;

  // dr/dP = dr/dp dp/dP
  const Eigen::Matrix2d d_r_d_p = (f * d) * Eigen::Matrix2d::Identity() + (2.0 * f * (k1 + 2.0 * k2 * r2)) * p * p.transpose();
  Eigen::Matrix<double, 2, 3> d_p_d_P;
  d_p_d_P << -iz, 0.0, P.x() * iz * iz, 0.0, -iz, P.y() * iz * iz;
  const Eigen::Matrix<double, 2, 3> d_r_d_P = d_r_d_p * d_p_d_P;
  if (jacobians[0]) {
    // dP/dw = -R hat(X) Jr(w) = -hat(R X) R Jr(w) = -hat(R X) Jl(w).
    const Mat3 Jl = Mat3::Identity() + B * W + C * W2;
    Jacobian<0> J(jacobians[0]);
    J.block<2, 3>(0, 0).noalias() = -(d_r_d_P * hat(RX)) * Jl;
    J.block<2, 3>(0, 3) = d_r_d_P;
    J.col(6) = d * p;
    J.col(7) = (f * r2) * p;
    J.col(8) = (f * r2 * r2) * p;
  }
  if (jacobians[1]) {
    Jacobian<1> J(jacobians[1]);
    J.noalias() = d_r_d_P * R;
  }
  return true;
}

}  // namespace sulvio
