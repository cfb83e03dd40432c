#include "sulvio/factors/reprojection.hpp"

#include <cmath>

#include "sulvio/core/assert.hpp"

namespace sulvio {
namespace {

/// Shared core: residual and the Jacobians w.r.t. the body pose (stored [qx qy qz qw tx ty tz]) and
/// the world point. The body rotation is built once as a matrix from the stored quaternion,
/// normalized as SO3 normalizes it; T_c_b's rotation comes as a matrix from the factor.
bool reproject(const CameraModel& cam, const Mat3& R_c_b, const Vec3& t_c_b, const double* T_w_b, const Vec3& X_w, const Vec2& uv,
               double* residual, double* d_r_d_T, double* d_r_d_X) {
  Eigen::Quaterniond q(T_w_b[3], T_w_b[0], T_w_b[1], T_w_b[2]);
  const double n = q.norm();
  SULVIO_ASSERT(std::isfinite(n) && n > 1e-12, "reprojection: a zero or non-finite pose quaternion");
  q.coeffs() /= n;
  const Mat3 R_w_b = q.toRotationMatrix();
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
