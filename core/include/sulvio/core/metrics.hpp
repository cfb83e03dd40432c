// Trajectory evaluation: timestamp association, ATE, the paper's frame-to-frame RPE, and RPE over
// sub-trajectories of fixed travelled distance.
//
// Association (as evo's associate_trajectories): for each stamp of the SHORTER trajectory, the
// nearest stamp of the longer one, kept if |dt| <= max_diff; ties go to the earlier stamp.
//
// ATE: e_i = |t_gt_i - t_est_i'| with est' = alignment(est); statistics as evo's APE translation
// part (rmse, mean, median, std, min, max; median averages the two middle values).
//
// Frame-to-frame RPE (Choi, Park, Hwang, Kim, "Statistical Uncertainty Learning for Robust
// Visual-Inertial State Estimation"): for consecutive associated pairs i, i+1,
//   T_rel = T_i^-1 T_i+1 for gt and for est',
//   e_t = |t_rel_est - t_rel_gt|,  e_R = arccos((trace(R_rel_est^T R_rel_gt) - 1) / 2),
// reported as RMSE in cm and degrees. The angle is computed as |Log(R_rel_est^T R_rel_gt)|, which is
// the same quantity without arccos' loss of precision near zero.
//
// RPE over distance d: for every start i, j is the first pose with travelled gt distance
// s_j - s_i >= d (our rule, KITTI-devkit style; evo and rpg_trajectory_evaluation pick the pose whose
// distance is closest to d within a tolerance instead); E = (T_gt_i^-1 T_gt_j)^-1 (T_est_i^-1 T_est_j),
// e_t = |t_E|, e_R = |Log(R_E)| (evo's relative error).
#pragma once

#include <utility>
#include <vector>

#include "sulvio/core/alignment.hpp"
#include "sulvio/core/sensors.hpp"

namespace sulvio {

struct ErrorStats {
  std::size_t count = 0;
  double rmse = 0.0, mean = 0.0, median = 0.0, std = 0.0, min = 0.0, max = 0.0;
};
ErrorStats compute_stats(std::vector<double> values);

/// Index pairs (gt index, est index), in time order.
using Association = std::vector<std::pair<std::size_t, std::size_t>>;
Association associate(const Trajectory& gt, const Trajectory& est, int64_t max_diff_ns);

/// Rotation angle between two rotations in radians, in [0, pi].
double rotation_angle(const SO3& a, const SO3& b);

struct RpeResult {
  double distance_m = 0.0;
  ErrorStats trans_m;          ///< |t_E| in m
  ErrorStats rot_deg;          ///< |Log(R_E)| in degrees
  double trans_percent = 0.0;  ///< mean of e_t / (s_j - s_i) in %
};

struct EvalOptions {
  AlignmentMode align = AlignmentMode::kSE3;
  int64_t max_diff_ns = 10'000'000;  ///< 0.01 s, evo's default
  std::vector<double> rpe_distances_m = {1.0, 2.0, 5.0, 10.0};
};

struct EvalResult {
  std::size_t gt_poses = 0, est_poses = 0, pairs = 0;
  Alignment alignment;
  ErrorStats ate_m;                  ///< translation after alignment
  ErrorStats ate_rot_deg;            ///< rotation angle after alignment
  ErrorStats f2f_trans_m;            ///< frame-to-frame translation error
  ErrorStats f2f_rot_deg;            ///< frame-to-frame rotation error
  std::vector<RpeResult> rpe;        ///< one per requested distance with at least one pair
  double gt_length_m = 0.0;          ///< travelled distance of the associated gt
};

/// Full evaluation. Throws std::invalid_argument if fewer than 2 poses associate.
EvalResult evaluate(const Trajectory& gt, const Trajectory& est, const EvalOptions& options);

}  // namespace sulvio
