// Trajectory alignment: find (s, R, t) with p_gt ~= s R p_est + t over associated positions.
//
//   se3 / sim3: Umeyama, "Least-squares estimation of transformation parameters between two point
//               patterns", IEEE PAMI 13(4), 1991, eqs. 34-42 (the same estimator as evo's
//               umeyama_alignment: covariance normalised by n, reflection guard on det(U) det(V)).
//   posyaw:     4-DoF (translation + yaw about world z), the gauge of a VIO with known gravity, as in
//               Zhang & Scaramuzza, "A Tutorial on Quantitative Trajectory Evaluation for Visual(-Inertial)
//               Odometry", IROS 2018. With centred points d_i (est), m_i (gt) the yaw maximises
//               trace(Rz(a) C), C = sum d_i m_i^T, so a = atan2(C01 - C10, C00 + C11).
#pragma once

#include <string>
#include <vector>

#include "sulvio/core/se3.hpp"

namespace sulvio {

enum class AlignmentMode { kNone, kSE3, kSim3, kPosYaw };

/// "none" | "se3" | "sim3" | "posyaw"
std::string to_string(AlignmentMode m);
/// Parse the names above; false if unknown.
bool parse_alignment_mode(const std::string& s, AlignmentMode* m);

/// Similarity transform gt <- est.
struct Alignment {
  SO3 R;
  Vec3 t = Vec3::Zero();
  double scale = 1.0;

  Vec3 apply(const Vec3& p_est) const { return scale * (R * p_est) + t; }
  /// Apply to a pose T_w_b of the estimate: rotation R R_w_b, position s R t_w_b + t.
  SE3 apply(const SE3& T_w_b) const { return SE3(R * T_w_b.so3(), apply(T_w_b.translation())); }
};

/// Best alignment of est onto gt (same length, index-associated). se3/sim3 need >= 3 non-collinear
/// points: with fewer (or collinear ones) the result is the identity rotation, unit scale and the
/// translation that matches the centroids. posyaw with a single point gives yaw 0.
Alignment align_trajectories(AlignmentMode mode, const std::vector<Vec3>& est, const std::vector<Vec3>& gt);

}  // namespace sulvio
