#include "sulvio/factors/reprojection.hpp"

namespace sulvio {
namespace {

/// Shared core: residual and the Jacobians w.r.t. the body pose and the world point.
bool reproject(const CameraModel& cam, const SE3& T_c_b, const SE3& T_w_b, const Vec3& X_w, const Vec2& uv, double* residual,
               double* d_r_d_T, double* d_r_d_X) {
  const Mat3 R_w_b = T_w_b.rotation_matrix();
  const Vec3 p_b = R_w_b.transpose() * (X_w - T_w_b.translation());
  const Vec3 p_c = T_c_b * p_b;
  Vec2 px;
  Eigen::Matrix<double, 2, 3> d_uv_d_pc;
  if (!cam.project(p_c, &px, (d_r_d_T || d_r_d_X) ? &d_uv_d_pc : nullptr)) return false;
  Eigen::Map<Vec2> r(residual);
  r = px - uv;
  if (d_r_d_T || d_r_d_X) {
    const Eigen::Matrix<double, 2, 3> d_r_d_pb = d_uv_d_pc * T_c_b.rotation_matrix();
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
  return reproject(*camera_, T_c_b_, load_se3(params[0]), Vec3(params[1][0], params[1][1], params[1][2]), uv_, residual,
                   jacobians ? jacobians[0] : nullptr, jacobians ? jacobians[1] : nullptr);
}

bool PoseOnlyReprojectionFactor::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  return reproject(*camera_, T_c_b_, load_se3(params[0]), X_w_, uv_, residual, jacobians ? jacobians[0] : nullptr, nullptr);
}

}  // namespace sulvio
