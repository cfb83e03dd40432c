// The map from a landmark's world covariance to one observation's pixel information, shared by the
// geometric (Phase 1) and multiview (Phase 2) learners:
//
//   C_ij = J_pi R_c_w Sigma_j R_c_w' J_pi'      (px^2; J_pi = d uv / d p_c of the camera model)
//   Omega_ij = clip(C_ij)^-1 + lambda I         (1/px^2)
//
// clip() bounds C's eigenvalues to [min_sigma^2, max_sigma^2], so that Omega is finite and positive
// definite for every input (a rank-deficient Sigma, a point on the optical axis, a NaN).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "sulvio/learning/learner.hpp"

namespace sulvio::learning {

struct PixelMapping {
  double lambda = 0.0;        ///< information added to every Omega, 1/px^2
  double min_sigma_px = 0.05; ///< lower bound of C's eigenvalues (as a sigma)
  double max_sigma_px = 20.0; ///< upper bound
};

/// d uv / d p_w = J_pi R_c_w of the point p_w seen by the camera at T_w_c; false if the point does not
/// project (not in front of the camera, outside the model's domain).
bool point_jacobian(const CameraModel& camera, const SE3& T_w_c, const Vec3& p_w, Eigen::Matrix<double, 2, 3>* JR);

/// C = J R Sigma R' J' for the point p_w seen by the camera at T_w_c; false if the point does not
/// project (behind the camera, outside the model's domain).
bool pixel_covariance(const CameraModel& camera, const SE3& T_w_c, const Vec3& p_w, const Mat3& sigma_w, Mat2* C);

/// clip(C)^-1 + lambda I; a non-finite C gives the information of max_sigma_px.
Mat2 information_from_covariance(const Mat2& C, const PixelMapping& m);

/// d uv / d p_w (point_jacobian) of every observation of a landmark, with its camera in the rig and its
/// pose T_w_c; ok[k] false where the rig lacks the camera or the point does not project.
struct ViewJacobians {
  std::vector<Eigen::Matrix<double, 2, 3>> JR;
  std::vector<char> ok;
  int usable = 0;
};
void view_jacobians(const Landmark& landmark, const Rig& rig, ViewJacobians* views);

/// For every view k that projects and is not yet `mapped`: out[k] = information_from_covariance(JR_k
/// Sigma JR_k') where that covariance is finite, and mapped[k] set. The per-landmark form of
/// pixel_covariance() and information_from_covariance() (a learner's landmark_information()).
void map_views(const ViewJacobians& views, const Mat3& sigma_w, const PixelMapping& m, std::vector<Mat2>* out, std::vector<char>* mapped);

/// The Phase 1 covariance of a landmark from its views: (sum_k J_k' J_k)^-1 sigma_px^2, J_k = d uv_k /
/// d p_w of observation k (its camera in rig, its pose T_w_c). Observations whose camera the rig does not
/// have, or that do not project, are left out. False if fewer than two remain or the views do not fix
/// the point (the normal matrix' condition beyond 1e12).
bool triangulation_covariance(const Landmark& landmark, const Rig& rig, double sigma_px, Mat3* sigma_w);
/// The same from the views' Jacobians.
bool triangulation_covariance(const ViewJacobians& views, double sigma_px, Mat3* sigma_w);
/// The same with a cache per thread (1024 entries, direct-mapped by landmark id): the window asks for
/// every observation of a landmark in a row, tracking for the same snapshot landmarks on every frame,
/// and the covariance is the same for all of them. An entry is keyed by the landmark's id, position
/// and observation count, its first and last views' camera and pose, the rig's camera models and
/// sigma_px, compared exactly.
bool triangulation_covariance_cached(const Landmark& landmark, const Rig& rig, double sigma_px, Mat3* sigma_w);

/// The Phase 2 covariance (Algorithm 1): observation i's normalized coordinate back-projected at its
/// optimized depth d_i = (T_c_w,i p_j).z through T_w_c,i, and the scatter of those points around p_j,
/// divided by n - 1. `diagonal`: keep the diagonal only (the authors' public code). Only inlier
/// observations count; false if fewer than max(2, min_observations) are left.
bool multiview_covariance(const Landmark& landmark, int min_observations, bool diagonal, Mat3* sigma_w);

}  // namespace sulvio::learning
