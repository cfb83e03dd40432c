#include "sulvio/estimator/options.hpp"

#include <cmath>
#include <cstdio>

namespace sulvio::estimator {

bool EstimatorOptions::is_valid(std::string* why) const {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return false;
  };
  std::string f;
  if (!frontend.is_valid(&f)) return fail("frontend: " + f);
  if (!(imu.gravity_m_s2 > 0.0)) return fail("imu.gravity_m_s2 must be > 0");
  if (!(imu.noise_scale > 0.0) || !(imu.walk_scale > 0.0)) return fail("imu.noise_scale and imu.walk_scale must be > 0");
  if (!(imu.warn_gap_s > 0.0) || !(imu.max_gap_s >= imu.warn_gap_s)) return fail("need 0 < imu.warn_gap_s <= imu.max_gap_s");
  // Durations are turned into int64 nanoseconds: keep them to what makes sense (and fits).
  for (double d : {imu.warn_gap_s, imu.max_gap_s, init.window_s, init.align_keyframe_dt_s, keyframe.min_interval_s, keyframe.max_interval_s,
                   keyframe.still_max_interval_s})
    if (!(d <= 3600.0)) return fail("durations (imu.*_gap_s, init.window_s, init.align_keyframe_dt_s, keyframe.*_interval_s) must be at most 3600 s");
  if (!(init.window_s > 0.0)) return fail("init.window_s must be > 0");
  if (!(init.align_keyframe_dt_s > 0.0) || !(init.align_keyframe_dt_s * 2.0 <= init.window_s))
    return fail("init.align_keyframe_dt_s must be > 0 and at most half of init.window_s");
  if (!(init.align_gravity_tolerance > 0.0 && init.align_gravity_tolerance < 1.0)) return fail("init.align_gravity_tolerance must be in (0, 1)");
  if (!(init.align_max_residual_m > 0.0)) return fail("init.align_max_residual_m must be > 0");
  for (double s : {init.prior_position_sigma_m, init.prior_yaw_sigma_rad, init.prior_roll_pitch_sigma_rad, init.prior_gyro_bias_sigma_rad_s,
                   init.prior_accel_bias_sigma_m_s2, init.prior_velocity_rest_sigma_m_s, init.prior_velocity_moving_sigma_m_s})
    if (!(s > 0.0)) return fail("init.prior_*_sigma must be > 0");
  if (init.min_stereo_landmarks < 3) return fail("init.min_stereo_landmarks must be >= 3");
  if (!(keyframe.min_interval_s >= 0.0) || !(keyframe.max_interval_s > keyframe.min_interval_s))
    return fail("need 0 <= keyframe.min_interval_s < keyframe.max_interval_s");
  if (!(keyframe.min_parallax_px > 0.0)) return fail("keyframe.min_parallax_px must be > 0");
  if (!(keyframe.still_parallax_px >= 0.0) || !(keyframe.still_parallax_px < keyframe.min_parallax_px))
    return fail("need 0 <= keyframe.still_parallax_px < keyframe.min_parallax_px");
  if (!(keyframe.still_max_interval_s >= keyframe.max_interval_s) || !(keyframe.still_max_interval_s <= 0.5 * kImuRetentionS)) {
    char bound[32];
    std::snprintf(bound, sizeof bound, "%.1f", 0.5 * kImuRetentionS);
    return fail(std::string("need keyframe.max_interval_s <= keyframe.still_max_interval_s <= ") + bound + " s (half of the IMU the estimator keeps)");
  }
  if (!(keyframe.min_tracked_ratio >= 0.0 && keyframe.min_tracked_ratio <= 1.0)) return fail("keyframe.min_tracked_ratio must be in [0, 1]");
  if (keyframe.min_tracked < 0) return fail("keyframe.min_tracked must be >= 0");
  if (!(tracking.huber_px > 0.0) || !(mapping.huber_px > 0.0)) return fail("huber_px must be > 0");
  if (!(tracking.chi2_threshold > 0.0) || !(mapping.chi2_threshold > 0.0)) return fail("chi2_threshold must be > 0");
  if (tracking.max_iterations < 1) return fail("tracking.max_iterations must be >= 1");
  if (tracking.min_inliers < 4) return fail("tracking.min_inliers must be >= 4");
  if (tracking.lost_frames_to_reset < 1) return fail("tracking.lost_frames_to_reset must be >= 1");
  if (tracking.lost_keyframe_min_stereo < 3) return fail("tracking.lost_keyframe_min_stereo must be >= 3");
  if (!(tracking.ransac_threshold_px > 0.0)) return fail("tracking.ransac_threshold_px must be > 0");
  if (!(tracking.reference_horizon_s >= 0.0)) return fail("tracking.reference_horizon_s must be >= 0");
  if (mapping.window_keyframes < 2) return fail("mapping.window_keyframes must be >= 2");
  if (!(mapping.divergence_speed_m_s >= 0.0) || !(mapping.divergence_accel_bias_m_s2 >= 0.0) || !(mapping.divergence_gyro_bias_rad_s >= 0.0))
    return fail("mapping.divergence_* must be >= 0 (0: no bound)");
  if (mapping.window_keyframes > 40) return fail("mapping.window_keyframes must be <= 40 (the solver's variables per factor)");
  if (!(mapping.function_tolerance > 0.0 && mapping.function_tolerance < 1.0)) return fail("mapping.function_tolerance must be in (0, 1)");
  if (mapping.max_iterations < 1 || mapping.refine_iterations < 0) return fail("mapping.max_iterations >= 1, mapping.refine_iterations >= 0");
  if (!(mapping.min_depth_m > 0.0) || !(mapping.max_depth_m > mapping.min_depth_m)) return fail("need 0 < mapping.min_depth_m < mapping.max_depth_m");
  if (!(mapping.stereo_max_error_px > 0.0)) return fail("mapping.stereo_max_error_px must be > 0");
  if (!(mapping.min_parallax_deg > 0.0)) return fail("mapping.min_parallax_deg must be > 0");
  if (mapping.solver_threads < 1) return fail("mapping.solver_threads must be >= 1");
  if (learner.name.empty()) return fail("learner.name must not be empty");
  return true;
}

}  // namespace sulvio::estimator
