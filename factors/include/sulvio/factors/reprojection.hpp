// Reprojection residuals of the VIO: a landmark observed by camera c of the body pose T_w_b.
//
// Parametrization: a WORLD point X_w. The paper's multiview learner estimates world-frame 3D
// covariances of landmarks and propagates them to pixels through J_pi R_cw, which needs X_w directly;
// an anchored inverse depth would make every landmark covariance depend on its anchor pose and would
// couple each observation to two poses. The world point keeps the Schur blocks 3x3 and one pose per
// observation.
// Stereo: two mono observations (one factor per camera), not one 4-vector: each camera's pixel gets
// its own 2x2 information from the learner, a left-only track needs no special case, and the 2-row
// Schur kernel is the fastest one.
//
//   p_b = T_w_b^-1 X_w,  p_c = T_c_b p_b,  r = pi_c(p_c) - uv        (pixels, unwhitened)
//   d p_c / d T_w_b = R_c_b [-I, hat(p_b)]     (right perturbation, [rho; theta])
//   d p_c / d X_w   = R_c_b R_w_b'
// Behind the camera or outside the valid model: evaluate() returns false. The per-observation 2x2
// information (1/px^2) is passed to the solver beside the factor, never stored in it.
#pragma once

#include <memory>

#include "sulvio/core/camera.hpp"
#include "sulvio/core/factor.hpp"

namespace sulvio {

class ReprojectionFactor final : public SizedFactor<2, 6, 3> {
 public:
  /// camera and T_b_c are shared by all observations of that camera; uv in pixels.
  ReprojectionFactor(std::shared_ptr<const CameraModel> camera, const SE3& T_b_c, const Vec2& uv)
      : camera_(std::move(camera)), T_c_b_(T_b_c.inverse()), R_c_b_(T_c_b_.rotation_matrix()), uv_(uv) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override;

  /// The measurement and the camera, for whoever saves the problem (a recorded window).
  const std::shared_ptr<const CameraModel>& camera() const { return camera_; }
  const SE3& T_c_b() const { return T_c_b_; }
  const Vec2& uv() const { return uv_; }

 private:
  std::shared_ptr<const CameraModel> camera_;
  SE3 T_c_b_;
  Mat3 R_c_b_;  ///< T_c_b_'s rotation as a matrix, once (evaluate() is the solver's innermost call)
  Vec2 uv_;
};

/// Pose-only variant for per-frame PnP tracking: the landmark X_w is a constant of the factor.
class PoseOnlyReprojectionFactor final : public SizedFactor<2, 6> {
 public:
  PoseOnlyReprojectionFactor(std::shared_ptr<const CameraModel> camera, const SE3& T_b_c, const Vec3& X_w, const Vec2& uv)
      : camera_(std::move(camera)), T_c_b_(T_b_c.inverse()), R_c_b_(T_c_b_.rotation_matrix()), X_w_(X_w), uv_(uv) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override;

 private:
  std::shared_ptr<const CameraModel> camera_;
  SE3 T_c_b_;
  Mat3 R_c_b_;
  Vec3 X_w_;
  Vec2 uv_;
};

}  // namespace sulvio
