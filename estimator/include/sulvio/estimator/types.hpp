// What the estimator hands out: navigation states, per-frame results, finished keyframes and the
// window diagnostics.
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "sulvio/core/se3.hpp"

namespace sulvio::estimator {

using Mat12 = Eigen::Matrix<double, 12, 12>;

/// Body state: pose, velocity, biases.
struct NavState {
  int64_t t_ns = 0;
  SE3 T_w_b;
  Vec3 v_w = Vec3::Zero();   ///< m/s, world frame
  Vec3 b_g = Vec3::Zero();   ///< rad/s
  Vec3 b_a = Vec3::Zero();   ///< m/s^2
};

enum class FrameStatus {
  kInitializing,  ///< no pose yet
  kTracking,      ///< pose from the visual-inertial tracking
  kImuOnly,       ///< too few visual inliers: the pose is the IMU prediction
  kSkipped,       ///< the frame could not be used (missing image, IMU not covering it)
};
const char* to_string(FrameStatus s);

struct FrameTimings {
  double frontend_ms = 0.0;
  double tracking_ms = 0.0;     ///< prediction, matching and pose optimization
  double learner_ms = 0.0;      ///< of tracking_ms: the learner's forward pass (information())
  double mapping_ms = 0.0;      ///< window work in this call (deterministic), or the wait for the mapping thread
  double total_ms = 0.0;
};

struct FrameResult {
  int64_t t_ns = 0;
  FrameStatus status = FrameStatus::kInitializing;
  NavState state;               ///< valid when status is kTracking or kImuOnly
  int features = 0;             ///< features the frontend reports in this frame
  int stereo = 0;
  int matched = 0;              ///< features that are map landmarks
  int inliers = 0;              ///< observations kept by the pose optimization
  bool keyframe = false;
  /// Why the frame became a keyframe: KeyframeDecision::reason, "initialized" (the window's newest
  /// keyframe at the initialization), "lost" (a keyframe at the IMU prediction after tracking lost
  /// its landmarks), or "" for none.
  const char* keyframe_reason = "";
  double parallax_px = std::numeric_limits<double>::quiet_NaN();  ///< the keyframe policy's rotation-compensated parallax (NaN: unknown or not computed)
  FrameTimings timings;
};

/// A keyframe whose state will not change any more (it left the window, or the run ended).
struct FinishedKeyframe {
  int64_t t_ns = 0;
  NavState state;
};

/// After a window BA: the oldest and newest keyframe poses and their joint covariance (12 x 12, the
/// right-tangent [rho; theta] of each), when MappingOptions::window_covariance is on.
struct WindowDiagnostics {
  int64_t t_oldest_ns = 0, t_newest_ns = 0;
  SE3 T_w_oldest, T_w_newest;
  Mat12 covariance = Mat12::Zero();
  int keyframes = 0, landmarks = 0, observations = 0;
  int iterations = 0;
  double ba_ms = 0.0, marginalization_ms = 0.0;
  /// Where the window's time went: new variables, factors and landmarks; the LM solves; outlier
  /// removal; the learner's backward pass; covariances (the window's, and the landmarks' a learner
  /// asked for); the snapshot for tracking.
  double setup_ms = 0.0, solve_ms = 0.0, outlier_ms = 0.0, learner_ms = 0.0, covariance_ms = 0.0, snapshot_ms = 0.0;
  /// The learner's forward pass over every window observation: the first is part of setup_ms, those
  /// of later alternations are counted here only.
  double learner_forward_ms = 0.0;
  int alternations = 1;         ///< forward/backward rounds (UncertaintyLearner::alternations())
  int outliers_removed = 0;
};

/// Something the estimator wants the user to know (the tools log it).
struct EstimatorEvent {
  int64_t t_ns = 0;
  enum class Level { kDebug, kInfo, kWarning } level = Level::kInfo;
  std::string message;
};

}  // namespace sulvio::estimator
