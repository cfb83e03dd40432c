#include "sulvio/factors/reprojection.hpp"

#include <cmath>

#include "sulvio/core/assert.hpp"

namespace sulvio {
namespace {

/// The rotation of the stored quaternion q = [x y z w] after normalization, without normalizing:
/// with s = 2 / |q|^2 the usual entries (1 - s(y^2 + z^2), s(xy - zw), ...) are those of q / |q|.
/// The solver keeps its quaternions unit to rounding, so 1 / |q|^2 is taken as 2 - |q|^2 when
/// ||q|^2 - 1| < 1e-8 (the error is (|q|^2 - 1)^2 < 1e-16, a rounding): no square root or division
/// on the critical path of the solver's innermost call.
Mat3 rotation_of_stored_quaternion(const double* q) {
  const double x = q[0], y = q[1], z = q[2], w = q[3];
  const double n2 = x * x + y * y + z * z + w * w;
  SULVIO_ASSERT(std::isfinite(n2) && n2 > 1e-24, "reprojection: a zero or non-finite pose quaternion");
  const double e = n2 - 1.0;
  const double s = (e < 1e-8 && e > -1e-8) ? 2.0 * (1.0 - e) : 2.0 / n2;
  const double xs = x * s, ys = y * s, zs = z * s;
  const double wx = w * xs, wy = w * ys, wz = w * zs, xx = x * xs, xy = x * ys, xz = x * zs, yy = y * ys, yz = y * zs, zz = z * zs;
  Mat3 R;
  R << 1.0 - (yy + zz), xy - wz, xz + wy,  //
      xy + wz, 1.0 - (xx + zz), yz - wx,   //
      xz - wy, yz + wx, 1.0 - (xx + yy);
  return R;
}

/// Shared core: residual and the Jacobians w.r.t. the body pose (stored [qx qy qz qw tx ty tz]) and
/// the world point. T_c_b's rotation comes as a matrix from the factor.
bool reproject(const CameraModel& cam, const Mat3& R_c_b, const Vec3& t_c_b, const double* T_w_b, const Vec3& X_w, const Vec2& uv,
               double* residual, double* d_r_d_T, double* d_r_d_X) {
  const Mat3 R_w_b = rotation_of_stored_quaternion(T_w_b);
  const Vec3 p_b = R_w_b.transpose() * (X_w - Vec3(T_w_b[4], T_w_b[5], T_w_b[6]));
  const Vec3 p_c = R_c_b * p_b + t_c_b;
  Vec2 px;
  Eigen::Matrix<double, 2, 3> d_uv_d_pc;
  if (!cam.project(p_c, &px, (d_r_d_T || d_r_d_X) ? &d_uv_d_pc : nullptr)) return false;
  Eigen::Map<Vec2> r(residual);
  r = px - uv;
  if (d_r_d_T || d_r_d_X) {
    const Eigen::Matrix<double, 2, 3> d_r_d_pb = d_uv_d_pc * R_c_b;
    if (d_r_d_T) {
      Eigen::Map<Eigen::Matrix<double, 2, 6, Eigen::RowMajor>> J(d_r_d_T);
      J.leftCols<3>() = -d_r_d_pb;
      J.rightCols<3>() = d_r_d_pb * hat(p_b);
    }
    if (d_r_d_X) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> J(d_r_d_X);
      J = d_r_d_pb * R_w_b.transpose();
    }
  }
  return true;
}

}  // namespace

bool ReprojectionFactor::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  return reproject(*camera_, R_c_b_, T_c_b_.translation(), params[0], Vec3(params[1][0], params[1][1], params[1][2]), uv_, residual,
                   jacobians ? jacobians[0] : nullptr, jacobians ? jacobians[1] : nullptr);
}

bool PoseOnlyReprojectionFactor::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  return reproject(*camera_, R_c_b_, T_c_b_.translation(), params[0], X_w_, uv_, residual, jacobians ? jacobians[0] : nullptr, nullptr);
}

}  // namespace sulvio
