// Every parameter of the estimator, with EuRoC defaults. The tools layer maps a YAML config onto
// these structs (tools/sulvio/config.cpp); data/config/euroc.yaml lists them all with their defaults.
#pragma once

#include <map>
#include <string>

#include "sulvio/frontend/stereo_frontend.hpp"

namespace sulvio::estimator {

struct ImuOptions {
  double gravity_m_s2 = 9.81;       ///< magnitude of gravity in the world frame (along -z)
  /// Multiplies sensor.yaml's noise densities (white noise and random walk). Real IMUs are worse than
  /// their datasheet (docs/imu.md: the real V1_02 residuals are 5-30x the white-noise model).
  double noise_scale = 1.0;
  double walk_scale = 1.0;          ///< multiplies the bias random-walk densities
  /// A gap between IMU samples longer than this is bridged by linear interpolation, with a warning.
  double warn_gap_s = 0.02;
  /// A gap longer than this cannot be bridged: the estimator restarts (reinitializes) after it.
  /// Measured by scripts/faults (docs/benchmarks/faults.md): interpolating across 200 ms costs 3.9 mm
  /// of ATE and across 500 ms 100 mm, a restart placed against the last map 1.8 and 1.5 mm.
  double max_gap_s = 0.1;
};

struct InitOptions {
  /// Length of the rest test and of the moving-start alignment window, s.
  double window_s = 1.0;
  /// Rest: accelerometer and gyro standard deviations over the window below these, and the median
  /// feature motion in the images below static_max_motion_px. A MAV at rest with its motors running
  /// vibrates: on the real V1_01 start the accelerometer's std is 0.3-1.1 m/s^2 and the gyro's
  /// 0.02-0.08 rad/s per second of data, so the images decide (OpenVINS' EuRoC config also uses 1.5).
  double static_max_accel_std_m_s2 = 1.5;
  double static_max_gyro_std_rad_s = 0.1;
  double static_max_motion_px = 1.5;
  /// Moving start: visual odometry keyframes this far apart, aligned with the IMU once they span
  /// window_s (gyro bias, velocities, gravity).
  double align_keyframe_dt_s = 0.1;
  /// |g| estimated by the alignment before it is fixed must be within this fraction of gravity_m_s2.
  double align_gravity_tolerance = 0.1;
  /// Largest position residual of the alignment (m) accepted.
  double align_max_residual_m = 0.05;
  /// Priors of the first state (gauge before the first marginalization): position and yaw tight,
  /// roll/pitch, biases as estimated.
  double prior_position_sigma_m = 1e-3;
  double prior_yaw_sigma_rad = 1e-3;
  double prior_roll_pitch_sigma_rad = 0.02;
  double prior_gyro_bias_sigma_rad_s = 0.005;
  double prior_accel_bias_sigma_m_s2 = 0.1;
  int min_stereo_landmarks = 20;    ///< landmarks a first keyframe needs
  /// Velocity prior of the first keyframe: at rest (zero) and after a moving-start alignment.
  double prior_velocity_rest_sigma_m_s = 0.01;
  double prior_velocity_moving_sigma_m_s = 0.1;
};

/// Seconds of IMU samples the estimator keeps: a keyframe interval must fit in it
/// (KeyframeOptions::still_max_interval_s is held to half of it).
inline constexpr double kImuRetentionS = 30.0;

struct KeyframeOptions {
  double min_interval_s = 0.1;       ///< never two keyframes closer than this
  double max_interval_s = 0.5;       ///< a keyframe after this, unless the camera is still (below)
  /// A still camera (median rotation-compensated parallax since the last keyframe below this) gets
  /// no keyframe for time alone until still_max_interval_s: a still view adds no constraint, and the
  /// marginalization it triggers drops the oldest keyframe's observations of every track still
  /// alive, which at a standstill is nearly all of them. With a keyframe every 0.5 s the whole window
  /// then moved by 2-4 cm at each keyframe during euroc MH_02's 7 s standstill (docs/estimator.md,
  /// Keyframes). 0: off.
  double still_parallax_px = 2.0;
  double still_max_interval_s = 5.0;  ///< a keyframe after this whatever the parallax (Kimera: 5 s); at most kImuRetentionS / 2
  double min_parallax_px = 12.0;     ///< median rotation-compensated motion of the tracks since the last keyframe
  double min_tracked_ratio = 0.6;    ///< map landmarks seen now / seen at the last keyframe
  int min_tracked = 50;              ///< or when fewer map landmarks than this are seen
};

struct TrackingOptions {
  double huber_px = 1.5;             ///< Huber threshold on the whitened residual (sigmas)
  double chi2_threshold = 5.991;     ///< 95% of chi^2(2): observations beyond are outliers
  int max_iterations = 8;
  int min_inliers = 12;              ///< fewer: the frame is bridged by the IMU alone
  /// After this many bridged frames in a row the estimator restarts: 100 (5 s at EuRoC's 20 Hz, as
  /// ORB-SLAM3's time_recently_lost) bridges a bright light or a plain wall filling the view for
  /// seconds, with keyframes from the few stereo matches left (below); 20 (1 s, until 2026-12-23)
  /// restarted there, and a restart costs seconds of re-initialization (docs/estimator.md).
  int lost_frames_to_reset = 100;
  /// Stereo matches a keyframe made while tracking is lost needs (InitOptions::min_stereo_landmarks
  /// for the first keyframe): the new tracks it triangulates give tracking landmarks again.
  int lost_keyframe_min_stereo = 8;
  double ransac_threshold_px = 2.0;  ///< PnP RANSAC (re-localization when the IMU prediction fails)
  /// The reference (the keyframe, or a tracked frame) moves to the last tracked frame when it is
  /// older than this: a still camera's keyframes come 5 s apart, and an IMU prediction over 5 s was
  /// 1.2 m off. 0: every tracked frame becomes the reference (a filter; its translation
  /// frame-to-frame error measured 1.2-1.5x, docs/estimator.md).
  double reference_horizon_s = 0.5;
};

struct MappingOptions {
  int window_keyframes = 10;
  int max_iterations = 8;            ///< LM iterations of the window BA
  int refine_iterations = 4;         ///< LM iterations after outliers were removed
  /// LM stops when the cost changes by less than this fraction. A window re-solved at every keyframe
  /// starts close to its optimum: after the first step the cost is within 0.3% of where it ends, and
  /// 1e-4 saves half the iterations of the solver's default 1e-6 (docs/estimator.md).
  double function_tolerance = 1e-4;
  double huber_px = 1.5;             ///< Huber threshold on the whitened residual (sigmas)
  double chi2_threshold = 5.991;     ///< observations beyond are removed after each BA
  double min_depth_m = 0.1;
  double max_depth_m = 40.0;
  double stereo_max_error_px = 1.0;  ///< triangulation check: reprojection error in both cameras
  double min_parallax_deg = 1.0;     ///< multi-view triangulation of mono tracks needs this parallax
  /// At marginalization, landmarks observed in the oldest keyframe whose tracks have ended and that
  /// are seen by at least two keyframes are marginalized with it (their information kept in the
  /// prior); the other observations in the oldest keyframe are dropped.
  bool marginalize_ended_tracks = true;
  int solver_threads = 1;
  /// Relative pose of the oldest and newest keyframe with its covariance after every BA (one extra
  /// factorization), for the consistency (NEES) check.
  bool window_covariance = false;
  /// A window BA has diverged when a keyframe of the window moves faster than this or a bias grows
  /// beyond its bound (VINS-Mono's failure detection uses 2.5 m/s^2 and 1 rad/s for the biases): its
  /// values go back to before the solve and the estimator restarts. With a 2 degree error in cam1's
  /// rotation the window ran away at 15-30 m/s for 25 s (docs/benchmarks/faults.md); the bound on the
  /// speed was a fixed 50 m/s until 2026-12-23. 0: no bound (a state that is not finite still fails).
  double divergence_speed_m_s = 10.0;
  double divergence_accel_bias_m_s2 = 2.5;
  double divergence_gyro_bias_rad_s = 1.0;
};

struct LearnerSelection {
  std::string name = "uniform";
  std::map<std::string, std::string> options;  ///< passed to the learner (learning/registry.hpp)
};

struct EstimatorOptions {
  FrontendOptions frontend;
  ImuOptions imu;
  InitOptions init;
  KeyframeOptions keyframe;
  TrackingOptions tracking;
  MappingOptions mapping;
  LearnerSelection learner;
  /// One thread in a fixed order (byte-identical output for the same input), instead of mapping on
  /// its own thread beside tracking.
  bool deterministic = false;

  bool is_valid(std::string* why) const;
};

}  // namespace sulvio::estimator
