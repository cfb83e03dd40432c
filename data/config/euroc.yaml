# sulvio estimator config with every key at its EuRoC default. One config serves real and simulated
# sequences; a config file need only name the keys it changes. Unknown keys are refused.
# Written by `sulvio run` into each output folder as config.yaml with the values in effect.

# The stereo frontend (docs/frontend.md).
frontend:
  equalization: none
  clahe_clip: 3.0
  target_features: 200  # features kept per frame
  min_distance_px: 15.0
  grid_cols: 8
  grid_rows: 6
  quality_level: 0.001
  min_detector_score: 2.0
  min_corner_ratio: 0.05  # smaller over larger eigenvalue of a corner's structure tensor: below it, a straight edge (docs/frontend.md)
  border_px: 8
  detection_candidates: 2
  klt_window: 11
  pyramid_levels: 2
  klt_iterations: 10
  klt_epsilon: 0.01
  stereo_klt_window: 11
  stereo_klt_iterations: 20
  stereo_klt_epsilon: 0.003
  max_fb_error_px: 0.5
  temporal_gain_compensation: true
  temporal_gain_min_change: 0.008
  reference_refinement: true
  reference_max_age: 1000
  refinement_max_shift_px: 0.5
  refinement_max_rms_dn: 10.0
  refinement_radius_px: 5
  drop_on_refinement_failure: true
  stereo_max_epipolar_px: 1.5
  stereo_min_depth_m: 0.1
  stereo_max_depth_m: 100.0
  stereo_default_depth_m: 3.0
  stereo_guess_radius_px: 60.0
  stereo_guess_min_neighbours: 3
  stereo_highpass_px: 31  # the stereo KLT on each pyramid level minus its mean over a 31 px box (0: the images as they are; docs/frontend.md)
  stereo_max_lr_error_px: 0.7
  stereo_gain_compensation: true
  ransac: auto
  ransac_threshold_px: 1.0
  ransac_confidence: 0.999
  ransac_max_iterations: 200
  ransac_seed: 7

# The IMU model: densities from imu0/sensor.yaml times these scales.
imu:
  gravity_m_s2: 9.81
  noise_scale: 1.0  # white-noise densities x this
  walk_scale: 1.0  # random-walk densities x this
  warn_gap_s: 0.02  # IMU gaps longer than this are bridged with a warning
  max_gap_s: 0.1  # longer ones restart the estimator

# Initialization: rest test, moving-start alignment, priors of the first state.
init:
  window_s: 1.0  # rest test / alignment span, s
  static_max_accel_std_m_s2: 1.5  # a MAV at rest vibrates (real V1_01: 0.3-1.1)
  static_max_gyro_std_rad_s: 0.1
  static_max_motion_px: 1.5
  align_keyframe_dt_s: 0.1
  align_gravity_tolerance: 0.1
  align_max_residual_m: 0.05
  prior_position_sigma_m: 0.001
  prior_yaw_sigma_rad: 0.001
  prior_roll_pitch_sigma_rad: 0.02
  prior_gyro_bias_sigma_rad_s: 0.005
  prior_accel_bias_sigma_m_s2: 0.1
  min_stereo_landmarks: 20
  prior_velocity_rest_sigma_m_s: 0.01
  prior_velocity_moving_sigma_m_s: 0.1

# Keyframe policy.
keyframe:
  min_interval_s: 0.1
  max_interval_s: 0.5  # a keyframe at least this often while the camera moves
  min_parallax_px: 12.0  # rotation-compensated median track motion for a keyframe
  still_parallax_px: 2.0  # below: the camera is still, no keyframe for time alone (0: off)
  still_max_interval_s: 5.0  # a keyframe at least this often, still or not
  min_tracked_ratio: 0.6
  min_tracked: 50

# Per-frame pose tracking (IMU-predicted, pose-only optimization).
tracking:
  huber_px: 1.5  # Huber threshold in sigmas of the whitened residual
  chi2_threshold: 5.991  # 95% of chi^2(2): outlier gate
  max_iterations: 8
  min_inliers: 12
  lost_frames_to_reset: 100  # bridged frames (IMU only, keyframes from few stereo matches) before a restart
  lost_keyframe_min_stereo: 8  # stereo matches a keyframe made while tracking is lost needs
  ransac_threshold_px: 2.0
  reference_horizon_s: 0.5  # the prediction starts from the last tracked frame once its reference is older (0: always)

# The sliding-window bundle adjustment and its marginalization.
mapping:
  window_keyframes: 10  # keyframes in the window
  max_iterations: 8
  refine_iterations: 4
  function_tolerance: 0.0001  # LM stops below this relative cost change
  huber_px: 1.5  # Huber threshold in sigmas of the whitened residual
  chi2_threshold: 5.991  # 95% of chi^2(2): outlier gate
  min_depth_m: 0.1
  max_depth_m: 40.0
  stereo_max_error_px: 1.0
  min_parallax_deg: 1.0
  marginalize_ended_tracks: true
  solver_threads: 1
  window_covariance: false  # oldest/newest covariance per BA (sulvio run turns it on with ground truth)
  divergence_speed_m_s: 10.0  # a keyframe faster than this: the window BA diverged, restart (0: no bound)
  divergence_accel_bias_m_s2: 2.5  # or an accelerometer bias beyond this
  divergence_gyro_bias_rad_s: 1.0  # or a gyro bias beyond this

# The uncertainty learner (learning/; `sulvio run --learner NAME` overrides the name): uniform,
# geometric, multiview, quality, oracle (simulated folders only). docs/learning.md lists every option.
learner:
  name: uniform
  options:
    sigma_px: 1.0  # uniform: one pixel sigma for all observations

# One thread in a fixed order: byte-identical output (`sulvio run --deterministic`).
deterministic: false
