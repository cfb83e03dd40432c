// Camera models: pinhole projection with radial-tangential (EuRoC, OpenCV "plumb bob" with k1 k2 p1
// p2) or equidistant (Kalibr "pinhole-equi", Kannala-Brandt with k1..k4) distortion.
//
// Frames: p_c is a point in the camera frame (x right, y down, z forward), in metres. Pixels (u, v)
// have their origin at the centre of the top-left pixel, as OpenCV and Kalibr.
//
//   radtan:  x = p_c.xy / z, r2 = |x|^2,
//            x_d = x (1 + k1 r2 + k2 r2^2) + [2 p1 x y + p2 (r2 + 2x^2);  p1 (r2 + 2y^2) + 2 p2 x y]
//   equi:    r = |p_c.xy|, th = atan2(r, z), th_d = th (1 + k1 th^2 + k2 th^4 + k3 th^6 + k4 th^8),
//            x_d = (th_d / r) p_c.xy   (Kannala & Brandt, PAMI 2006; on the angle, so fields of view
//            past 180 degrees project; Kalibr's pinhole-equi is the same map for z > 0). Cheirality:
//            th at most the image's farthest corner plus 0.25 rad (max_valid_angle())
//   both:    (u, v) = (fx x_d + cx, fy y_d + cy)
//
// Unprojection inverts the distortion by Newton's method and reports failure unless the reprojected
// pixel agrees to kUnprojectTolerancePx.
#pragma once

#include <Eigen/Core>
#include <filesystem>
#include <memory>
#include <vector>
#include <string>

#include "sulvio/core/se3.hpp"

namespace sulvio {


enum class DistortionModel { kNone, kRadTan, kEquidistant };

/// "none" | "radtan" | "equidistant"
std::string to_string(DistortionModel m);

class CameraModel {
 public:
  /// Pixel residual at which unproject() declares convergence.
  static constexpr double kUnprojectTolerancePx = 1e-9;

  virtual ~CameraModel() = default;

  /// Project p_c (camera frame, m) to pixels. Returns false behind the camera (z <= min depth; for
  /// equidistant: angle past max_valid_angle) or outside the region where the distortion is
  /// one-to-one. d_uv_d_p: optional 2x3 Jacobian.
  virtual bool project(const Vec3& p_c, Vec2* uv, Eigen::Matrix<double, 2, 3>* d_uv_d_p = nullptr) const = 0;

  /// Undistort pixel uv and lift it to a unit bearing in the camera frame. Returns false when the
  /// iteration does not reach kUnprojectTolerancePx or the pixel has no valid preimage.
  virtual bool unproject(const Vec2& uv, Vec3* bearing) const = 0;

  /// Undistorted normalized coordinates (x/z, y/z) of a pixel; false as unproject(), and for
  /// bearings at or beyond 90 degrees from the axis.
  virtual bool undistort_normalized(const Vec2& uv, Vec2* xy) const = 0;

  virtual int width() const = 0;
  virtual int height() const = 0;
  /// True if the pixel lies inside the image (with a margin in pixels).
  bool in_image(const Vec2& uv, double margin_px = 0.0) const {
    return uv.x() >= -0.5 + margin_px && uv.y() >= -0.5 + margin_px && uv.x() <= width() - 0.5 - margin_px &&
           uv.y() <= height() - 0.5 - margin_px;
  }
};

/// Pinhole intrinsics with one of the distortion models above.
class PinholeCamera final : public CameraModel {
 public:
  /// intrinsics = (fx, fy, cx, cy) in px; coeffs = (k1, k2, p1, p2) for radtan, (k1, k2, k3, k4) for
  /// equidistant, ignored for none. Non-positive focal lengths or image sizes are contract violations.
  PinholeCamera(int width, int height, const Vec4& intrinsics, DistortionModel model, const Vec4& coeffs);

  bool project(const Vec3& p_c, Vec2* uv, Eigen::Matrix<double, 2, 3>* d_uv_d_p = nullptr) const override;
  bool unproject(const Vec2& uv, Vec3* bearing) const override;
  bool undistort_normalized(const Vec2& uv, Vec2* xy) const override;
  int width() const override { return width_; }
  int height() const override { return height_; }

  /// Distort undistorted normalized coordinates; d_xd_d_x optional. False outside the valid radius.
  bool distort(const Vec2& x, Vec2* xd, Eigen::Matrix2d* d_xd_d_x = nullptr) const;

  const Vec4& intrinsics() const { return intrinsics_; }
  const Vec4& coefficients() const { return coeffs_; }
  DistortionModel distortion() const { return model_; }
  /// Largest undistorted radius (normalized) where the radial map is still increasing.
  double max_valid_radius() const { return max_radius_; }
  /// Equidistant only: largest angle from the optical axis that projects (rad): that of the image's
  /// farthest corner plus 0.25 rad, or less where th_d stops increasing. Below pi/2 for a field of
  /// view below 180 degrees: then nothing behind the image plane projects.
  double max_valid_angle() const { return max_theta_; }

 private:
  bool project_equidistant(const Vec3& p, Vec2* uv, Eigen::Matrix<double, 2, 3>* d_uv_d_p) const;
  bool undistort_planar(const Vec2& target_xd, Vec2* x) const;

  int width_, height_;
  Vec4 intrinsics_;
  DistortionModel model_;
  Vec4 coeffs_;
  double max_radius_;
  double max_theta_ = M_PI / 2.0;
};

/// Pixels per radian near the optical axis (the focal length for a pinhole model), for thresholds
/// given in pixels that are applied to angles. From the projection itself, so for any model.
double pixels_per_radian(const CameraModel& camera);

}  // namespace sulvio
