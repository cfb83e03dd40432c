// SO3: rotations as unit Hamilton quaternions (Eigen), with exp/log, Jacobians and right retraction.
//
// Conventions (docs/architecture.md):
//   R_a_b maps vectors of frame b into frame a.
//   Retraction is right-multiplied: R (+) d = R * Exp(d); R (-) S = Log(S^-1 R).
//   Every Jacobian of a group-valued output is taken in the right tangent space of input and output,
//   J = d Log(f(X)^-1 f(X Exp(d))) / d d  (Sola, Deray, Atchuthan, "A micro Lie theory for state
//   estimation in robotics", arXiv:1812.01537, eqs. 41-44; manif uses the same convention).
//
// Closed forms: Jr, Jl and their inverses are Sola et al. eqs. 143-146 (Barfoot, "State Estimation for
// Robotics", eq. 7.77 for Jl). Near theta = 0 the cancelling coefficients switch to Taylor series;
// near theta = pi the quaternion log is exact because it uses atan2 on the quaternion, never acos on
// the trace of the matrix.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <cmath>

#include "sulvio/core/assert.hpp"

namespace sulvio {

using Vec2 = Eigen::Vector2d;
using Vec3 = Eigen::Vector3d;
using Vec4 = Eigen::Vector4d;
using Mat3 = Eigen::Matrix3d;

/// Skew-symmetric matrix: hat(a) * b = a x b.
inline Mat3 hat(const Vec3& a) {
  Mat3 m;
  m << 0.0, -a.z(), a.y(),  //
      a.z(), 0.0, -a.x(),   //
      -a.y(), a.x(), 0.0;
  return m;
}

/// Inverse of hat; reads the three off-diagonal entries below the diagonal (no symmetry check).
inline Vec3 vee(const Mat3& m) { return Vec3(m(2, 1), m(0, 2), m(1, 0)); }

namespace lie_detail {
// Below this angle the coefficients with cancellation use their Taylor series. The series are
// truncated after theta^4; at 0.05 the truncation error is < 1e-13 and the closed forms lose < 1e-13.
inline constexpr double kSeriesTheta = 0.05;

/// (1 - cos t) / t^2, written with sin^2 so it has no cancellation.
inline double coef_b(double t) {
  if (t < 1e-4) return 0.5 - t * t / 24.0;
  const double s = std::sin(0.5 * t);
  return 2.0 * s * s / (t * t);
}
/// (t - sin t) / t^3
inline double coef_c(double t) {
  const double t2 = t * t;
  if (t < kSeriesTheta) return 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0;
  return (t - std::sin(t)) / (t2 * t);
}
/// 1/t^2 - (1 + cos t) / (2 t sin t) = 1/t^2 - cot(t/2) / (2t): finite at t = pi.
inline double coef_d(double t) {
  const double t2 = t * t;
  if (t < kSeriesTheta) return 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0;
  return 1.0 / t2 - std::cos(0.5 * t) / (2.0 * t * std::sin(0.5 * t));
}
}  // namespace lie_detail

/// Right Jacobian of SO3: Exp(w + d) ~= Exp(w) Exp(Jr(w) d).
inline Mat3 so3_right_jacobian(const Vec3& w) {
  const double t = w.norm();
  const Mat3 W = hat(w);
  return Mat3::Identity() - lie_detail::coef_b(t) * W + lie_detail::coef_c(t) * W * W;
}
/// Left Jacobian of SO3: Exp(w + d) ~= Exp(Jl(w) d) Exp(w). Jl(w) = Jr(-w).
inline Mat3 so3_left_jacobian(const Vec3& w) {
  const double t = w.norm();
  const Mat3 W = hat(w);
  return Mat3::Identity() + lie_detail::coef_b(t) * W + lie_detail::coef_c(t) * W * W;
}
/// Inverse of the right Jacobian (singular only at |w| = 2 pi).
inline Mat3 so3_right_jacobian_inv(const Vec3& w) {
  const Mat3 W = hat(w);
  return Mat3::Identity() + 0.5 * W + lie_detail::coef_d(w.norm()) * W * W;
}
/// Inverse of the left Jacobian.
inline Mat3 so3_left_jacobian_inv(const Vec3& w) {
  const Mat3 W = hat(w);
  return Mat3::Identity() - 0.5 * W + lie_detail::coef_d(w.norm()) * W * W;
}

class SO3 {
 public:
  static constexpr int kDof = 3;
  using Tangent = Vec3;
  using Jacobian = Mat3;

  SO3() : q_(Eigen::Quaterniond::Identity()) {}
  /// Normalizes q; a zero or non-finite quaternion is a contract violation.
  explicit SO3(const Eigen::Quaterniond& q) : q_(q) {
    const double n = q_.norm();
    SULVIO_ASSERT(std::isfinite(n) && n > 1e-12, "SO3 from a zero or non-finite quaternion");
    q_.coeffs() /= n;
  }
  /// From a rotation matrix; re-orthonormalizes through the quaternion.
  static SO3 from_matrix(const Mat3& R) { return SO3(Eigen::Quaterniond(R)); }

  static SO3 identity() { return SO3(); }

  /// Exp: R^3 -> SO3. Optional d_R_d_w = Jr(w).
  static SO3 exp(const Vec3& w, Mat3* d_R_d_w = nullptr) {
    const double t2 = w.squaredNorm();
    const double t = std::sqrt(t2);
    double real, imag_factor;  // q = [cos(t/2), sin(t/2)/t * w]
    if (t < 1e-4) {
      real = 1.0 - t2 / 8.0;
      imag_factor = 0.5 - t2 / 48.0;
    } else {
      real = std::cos(0.5 * t);
      imag_factor = std::sin(0.5 * t) / t;
    }
    if (d_R_d_w) *d_R_d_w = so3_right_jacobian(w);
    SO3 r;
    r.q_ = Eigen::Quaterniond(real, imag_factor * w.x(), imag_factor * w.y(), imag_factor * w.z());
    return r;
  }

  /// Log: SO3 -> R^3 with |w| in [0, pi]. Optional d_w_d_R = Jr^-1(w).
  Vec3 log(Mat3* d_w_d_R = nullptr) const {
    // q and -q are the same rotation; pick w >= 0 so that the angle lies in [0, pi].
    const double sign = q_.w() < 0.0 ? -1.0 : 1.0;
    const Vec3 v = sign * q_.vec();
    const double w = sign * q_.w();
    const double n = v.norm();
    Vec3 out;
    if (n < 1e-8) {
      // 2 atan(n/w)/n = 2/w (1 - n^2/(3 w^2)) + O(n^4); w ~ 1 here.
      out = (2.0 / w) * (1.0 - n * n / (3.0 * w * w)) * v;
    } else {
      out = (2.0 * std::atan2(n, w) / n) * v;
    }
    if (d_w_d_R) *d_w_d_R = so3_right_jacobian_inv(out);
    return out;
  }

  /// R^-1. Optional d_Rinv_d_R = -Adj(R) = -R.
  SO3 inverse(Mat3* d_inv_d_this = nullptr) const {
    if (d_inv_d_this) *d_inv_d_this = -matrix();
    SO3 r;
    r.q_ = q_.conjugate();
    return r;
  }

  /// this * other. d_Z_d_this = other^-1 (i.e. R_other^T), d_Z_d_other = I.
  SO3 compose(const SO3& other, Mat3* d_Z_d_this = nullptr, Mat3* d_Z_d_other = nullptr) const {
    if (d_Z_d_this) *d_Z_d_this = other.matrix().transpose();
    if (d_Z_d_other) d_Z_d_other->setIdentity();
    SO3 r;
    r.q_ = (q_ * other.q_).normalized();
    return r;
  }
  SO3 operator*(const SO3& other) const { return compose(other); }

  /// y = R p. d_y_d_R = -R hat(p), d_y_d_p = R.
  Vec3 act(const Vec3& p, Eigen::Matrix<double, 3, 3>* d_y_d_R = nullptr, Mat3* d_y_d_p = nullptr) const {
    const Mat3 R = matrix();
    if (d_y_d_R) *d_y_d_R = -R * hat(p);
    if (d_y_d_p) *d_y_d_p = R;
    return q_ * p;
  }
  Vec3 operator*(const Vec3& p) const { return q_ * p; }

  /// Right retraction R * Exp(d).
  SO3 plus(const Vec3& d) const { return compose(exp(d)); }
  /// Log(other^-1 this). d_d_this = Jr^-1(d), d_d_other = -Jl^-1(d).
  Vec3 minus(const SO3& other, Mat3* d_d_d_this = nullptr, Mat3* d_d_d_other = nullptr) const {
    const Vec3 d = other.inverse().compose(*this).log();
    if (d_d_d_this) *d_d_d_this = so3_right_jacobian_inv(d);
    if (d_d_d_other) *d_d_d_other = -so3_left_jacobian_inv(d);
    return d;
  }

  /// Adjoint: Exp(Adj d) R = R Exp(d). For SO3 it is the matrix itself.
  Mat3 adjoint() const { return matrix(); }

  Mat3 matrix() const { return q_.toRotationMatrix(); }
  const Eigen::Quaterniond& quaternion() const { return q_; }

 private:
  Eigen::Quaterniond q_;
};

}  // namespace sulvio
