// Multi-view geometry for the estimator: triangulation of a point from calibrated views, the minimal
// absolute-pose solver (P3P) and a RANSAC PnP around it.
//
// Observations are unit bearings in the camera frame (CameraModel::unproject), so every camera model
// and field of view is handled the same way. Errors are measured on the tangent plane of the
// observed bearing: r = B' u(p_c), with u = p_c / |p_c| and B a 3x2 orthonormal basis perpendicular
// to the bearing b; near the optical axis |r| is the normalized-plane error, i.e. pixels / focal.
//
// Triangulation: the midpoint-free linear (DLT-style) solution minimizing sum |b_i x (R_c_w,i p + t_i)|^2
// over p (the smallest right singular vector of the stacked cross-product rows, homogeneous), then
// Gauss-Newton on the tangent-plane errors (Hartley, Zisserman, "Multiple View Geometry", 2nd ed.,
// sec. 12.2 for the linear method).
//
// P3P: Grunert's formulation (Haralick, Lee, Ottenberg, Noelle, "Review and analysis of solutions of
// the three point perspective pose estimation problem", IJCV 13(3), 1994, sec. 2). With the distances
// s_i along the bearings, s2 = u s1, s3 = v s1 and the law of cosines
//   s1^2 (u^2 + v^2 - 2uv cos a) = a^2,  s1^2 (1 + v^2 - 2v cos b) = b^2,  s1^2 (1 + u^2 - 2u cos g) = c^2,
// eliminating u (it is rational in v) leaves a quartic in v; its coefficients are formed here by
// polynomial products rather than written out. Each real root gives the three camera-frame points, and
// the pose follows by absolute orientation (Umeyama, alignment.hpp).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <vector>

#include "sulvio/core/se3.hpp"

namespace sulvio {

/// A 3x2 orthonormal basis of the plane perpendicular to the unit vector b.
Eigen::Matrix<double, 3, 2> tangent_basis(const Vec3& b);

struct TriangulationInfo {
  double parallax_rad = 0.0;   ///< largest angle between two rays from the point to the camera centres
  double max_error = 0.0;      ///< largest tangent-plane error (normalized units: px / focal)
  double min_depth = 0.0;      ///< smallest distance along an observing bearing, m (negative: behind)
  int iterations = 0;          ///< Gauss-Newton iterations
};

/// Triangulate a point from n >= 2 views: T_w_c[i] the camera poses, bearing_c[i] the unit bearings.
/// False if the linear system is degenerate or the point ends up behind a camera; info is filled
/// whenever a point was computed.
bool triangulate(const std::vector<SE3>& T_w_c, const std::vector<Vec3>& bearing_c, Vec3* p_w, TriangulationInfo* info = nullptr);

/// All P3P solutions T_c_w (world to camera) for three non-collinear world points and their unit
/// bearings: at most four.
std::vector<SE3> solve_p3p(const std::array<Vec3, 3>& p_w, const std::array<Vec3, 3>& bearing_c);

struct PnpOptions {
  double threshold_rad = 2e-3;     ///< inlier: angle between bearing and predicted direction (e.g. px / focal)
  double confidence = 0.999;
  int max_iterations = 200;
  int min_inliers = 6;
  std::uint64_t seed = 7;
  /// A rotation prior R_c_w (e.g. from the gyro): hypotheses farther than prior_max_angle_rad from
  /// it are discarded before scoring.
  std::optional<SO3> rotation_prior;
  double prior_max_angle_rad = 0.1;
  bool refine = true;               ///< Gauss-Newton on the inliers, then re-classify
};

struct PnpResult {
  SE3 T_c_w;
  std::vector<char> inliers;
  int num_inliers = 0;
  int iterations = 0;
};

/// RANSAC over P3P for n >= 4 correspondences (world point, unit bearing). Deterministic for a
/// given seed. False if fewer than options.min_inliers agree on a pose.
bool pnp_ransac(const std::vector<Vec3>& p_w, const std::vector<Vec3>& bearing_c, const PnpOptions& options, PnpResult* result);

/// Gauss-Newton refinement of T_c_w on the tangent-plane errors of the given correspondences
/// (all used; pass inliers only). Returns false if the normal equations are singular.
bool refine_pose(const std::vector<Vec3>& p_w, const std::vector<Vec3>& bearing_c, SE3* T_c_w, int iterations = 8);

}  // namespace sulvio
