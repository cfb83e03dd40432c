// SE3: rigid transforms T_a_b = (R_a_b, t_a_b), p_a = T_a_b * p_b, with tangent [rho; theta].
//
// Conventions are those of so3.hpp: right retraction T (+) d = T * Exp(d), Jacobians in right tangent
// spaces. The tangent is ordered [rho (translation part); theta (rotation part)], as Sophus and
// Barfoot; GTSAM's Pose3 uses [omega; v] and must be permuted when porting.
//
// Exp([rho; theta]) = (Exp(theta), Jl(theta) rho)    (Barfoot, "State Estimation for Robotics", 7.85)
// Left Jacobian  Jl(xi) = [Jl(theta)  Q(rho,theta); 0  Jl(theta)]   with Q of Barfoot eq. 7.86b,
// right Jacobian Jr(xi) = Jl(-xi).
// Adjoint        Adj(T) = [R  hat(t) R; 0  R]     so that T Exp(d) = Exp(Adj(T) d) T.
#pragma once

#include <Eigen/Core>

#include "sulvio/core/so3.hpp"

namespace sulvio {

using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;
using Mat4 = Eigen::Matrix4d;

/// Barfoot's Q(rho, theta), the off-diagonal block of the SE3 left Jacobian.
inline Mat3 se3_q_matrix(const Vec3& rho, const Vec3& theta) {
  const double t = theta.norm();
  const double t2 = t * t;
  const Mat3 P = hat(rho);
  const Mat3 W = hat(theta);
  const Mat3 WP = W * P, PW = P * W, WPW = WP * W;
  // c1 = (t - sin t)/t^3, c2 = (t^2 + 2 cos t - 2)/(2 t^4), c3 = (2t - 3 sin t + t cos t)/(2 t^5)
  const double c1 = lie_detail::coef_c(t);
  double c2, c3;
  if (t < lie_detail::kSeriesTheta) {
    c2 = 1.0 / 24.0 - t2 / 720.0 + t2 * t2 / 40320.0;
    c3 = 1.0 / 120.0 - t2 / 2520.0 + t2 * t2 / 120960.0;
  } else {
    const double s = std::sin(t), c = std::cos(t);
    c2 = (t2 + 2.0 * c - 2.0) / (2.0 * t2 * t2);
    c3 = (2.0 * t - 3.0 * s + t * c) / (2.0 * t2 * t2 * t);
  }
  return 0.5 * P + c1 * (WP + PW + WPW) + c2 * (W * WP + PW * W - 3.0 * WPW) + c3 * (WPW * W + W * WPW);
}

/// Left Jacobian of SE3 in [rho; theta] order.
inline Mat6 se3_left_jacobian(const Vec6& xi) {
  const Vec3 rho = xi.head<3>(), theta = xi.tail<3>();
  const Mat3 Jl = so3_left_jacobian(theta);
  Mat6 J;
  J << Jl, se3_q_matrix(rho, theta), Mat3::Zero(), Jl;
  return J;
}
/// Right Jacobian of SE3: Exp(xi + d) ~= Exp(xi) Exp(Jr(xi) d).
inline Mat6 se3_right_jacobian(const Vec6& xi) { return se3_left_jacobian(-xi); }

/// Inverse of the SE3 left Jacobian (block inverse, exact).
inline Mat6 se3_left_jacobian_inv(const Vec6& xi) {
  const Vec3 rho = xi.head<3>(), theta = xi.tail<3>();
  const Mat3 Ji = so3_left_jacobian_inv(theta);
  Mat6 J;
  J << Ji, -Ji * se3_q_matrix(rho, theta) * Ji, Mat3::Zero(), Ji;
  return J;
}
inline Mat6 se3_right_jacobian_inv(const Vec6& xi) { return se3_left_jacobian_inv(-xi); }

class SE3 {
 public:
  static constexpr int kDof = 6;
  using Tangent = Vec6;
  using Jacobian = Mat6;

  SE3() : t_(Vec3::Zero()) {}
  SE3(const SO3& R, const Vec3& t) : R_(R), t_(t) {}
  SE3(const Eigen::Quaterniond& q, const Vec3& t) : R_(q), t_(t) {}
  /// From a 4x4 homogeneous matrix; the rotation block is re-orthonormalized.
  static SE3 from_matrix(const Mat4& T) { return SE3(SO3::from_matrix(T.topLeftCorner<3, 3>()), T.topRightCorner<3, 1>()); }
  static SE3 identity() { return SE3(); }

  /// Exp. Optional d_T_d_xi = Jr(xi).
  static SE3 exp(const Vec6& xi, Mat6* d_T_d_xi = nullptr) {
    const Vec3 rho = xi.head<3>(), theta = xi.tail<3>();
    if (d_T_d_xi) *d_T_d_xi = se3_right_jacobian(xi);
    return SE3(SO3::exp(theta), so3_left_jacobian(theta) * rho);
  }

  /// Log, rotation angle in [0, pi]. Optional d_xi_d_T = Jr^-1(xi).
  Vec6 log(Mat6* d_xi_d_T = nullptr) const {
    const Vec3 theta = R_.log();
    Vec6 xi;
    xi.head<3>().noalias() = so3_left_jacobian_inv(theta) * t_;
    xi.tail<3>() = theta;
    if (d_xi_d_T) *d_xi_d_T = se3_right_jacobian_inv(xi);
    return xi;
  }

  /// T^-1 = (R^T, -R^T t). Optional d_inv_d_T = -Adj(T).
  SE3 inverse(Mat6* d_inv_d_this = nullptr) const {
    if (d_inv_d_this) *d_inv_d_this = -adjoint();
    const SO3 Ri = R_.inverse();
    return SE3(Ri, -(Ri * t_));
  }

  /// this * other. d_Z_d_this = Adj(other^-1), d_Z_d_other = I.
  SE3 compose(const SE3& other, Mat6* d_Z_d_this = nullptr, Mat6* d_Z_d_other = nullptr) const {
    if (d_Z_d_this) *d_Z_d_this = other.inverse().adjoint();
    if (d_Z_d_other) d_Z_d_other->setIdentity();
    return SE3(R_ * other.R_, R_ * other.t_ + t_);
  }
  SE3 operator*(const SE3& other) const { return compose(other); }

  /// y = R p + t. d_y_d_T = [R, -R hat(p)], d_y_d_p = R.
  Vec3 act(const Vec3& p, Eigen::Matrix<double, 3, 6>* d_y_d_T = nullptr, Mat3* d_y_d_p = nullptr) const {
    if (d_y_d_T || d_y_d_p) {
      const Mat3 R = R_.matrix();
      if (d_y_d_T) *d_y_d_T << R, -R * hat(p);
      if (d_y_d_p) *d_y_d_p = R;
    }
    return R_ * p + t_;
  }
  Vec3 operator*(const Vec3& p) const { return R_ * p + t_; }

  /// Right retraction T * Exp(d).
  SE3 plus(const Vec6& d) const { return compose(exp(d)); }
  /// Log(other^-1 this). d_d_this = Jr^-1(d), d_d_other = -Jl^-1(d).
  Vec6 minus(const SE3& other, Mat6* d_d_d_this = nullptr, Mat6* d_d_d_other = nullptr) const {
    const Vec6 d = other.inverse().compose(*this).log();
    if (d_d_d_this) *d_d_d_this = se3_right_jacobian_inv(d);
    if (d_d_d_other) *d_d_d_other = -se3_left_jacobian_inv(d);
    return d;
  }

  /// Adj(T) = [R hat(t)R; 0 R] in [rho; theta] order.
  Mat6 adjoint() const {
    const Mat3 R = R_.matrix();
    Mat6 A;
    A << R, hat(t_) * R, Mat3::Zero(), R;
    return A;
  }

  Mat4 matrix() const {
    Mat4 T = Mat4::Identity();
    T.topLeftCorner<3, 3>() = R_.matrix();
    T.topRightCorner<3, 1>() = t_;
    return T;
  }
  const SO3& so3() const { return R_; }
  const Vec3& translation() const { return t_; }
  Mat3 rotation_matrix() const { return R_.matrix(); }
  const Eigen::Quaterniond& quaternion() const { return R_.quaternion(); }

 private:
  SO3 R_;
  Vec3 t_;
};

}  // namespace sulvio
