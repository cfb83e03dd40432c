// The solver benchmark on a VIO window: keyframes with pose, velocity and IMU biases, preintegrated
// IMU factors, bias random walks, a prior on the first state, and stereo reprojections of landmarks
// with per-observation 2x2 information, solved by sulvio and by Ceres on the same factors.
#pragma once

#include <filesystem>

#include "bench/bal_runs.hpp"

namespace sulvio::tools {

struct VioWindowOptions {
  int keyframes = 10;
  double keyframe_dt_s = 0.25;
  int landmarks = 400;
  double pixel_sigma = 0.7;
  unsigned seed = 1;
  std::filesystem::path calibration;  ///< EuRoC mav0 folder with cam0/cam1/imu0 sensor.yaml
};

struct VioWindowRuns {
  int keyframes = 0, landmarks = 0, observations = 0;
  BalRun sulvio, ceres;
  /// The same Solver solving again from its own result (a sliding window's next solve of the same
  /// structure): set-up and total of that second solve.
  double resolve_setup_s = 0.0, resolve_total_s = 0.0;
  int resolve_iterations = 0;
  /// Set-up of the same Solver after one factor was removed (a changed structure is rebuilt).
  double new_structure_setup_s = 0.0;
  /// Per-frame tracking: build and solve a pose-only problem (one SE3, stereo reprojections of
  /// known landmarks, Huber), mean over repetitions; and its set-up share.
  double pose_only_s = 0.0, pose_only_setup_s = 0.0;
  int pose_only_factors = 0;
};

VioWindowRuns run_vio_window(const VioWindowOptions& window, const BalRunOptions& run);

}  // namespace sulvio::tools
