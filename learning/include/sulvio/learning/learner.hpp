// The uncertainty-learner interface: every visual observation gets its own 2x2 information matrix
// (1/px^2) from a learner, and after each window bundle adjustment the learner sees the optimized
// window and may update what it knows (Choi, Park, Hwang, Kim, "Statistical Uncertainty Learning for
// Robust Visual-Inertial State Estimation": the forward pass weights the next BA and the per-frame
// tracking, the backward pass learns from the last BA).
//
// A learner knows measurements and states, never the solver or the factors: the estimator turns the
// information Omega into the factor's square-root information (L with L'L = Omega). Adding a learner
// takes one class and one registration line (registry.hpp; docs/learning.md has a complete example).
#pragma once

#include <cstdint>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "sulvio/core/camera.hpp"
#include "sulvio/core/quality.hpp"
#include "sulvio/core/se3.hpp"

namespace sulvio::learning {

using Mat2 = Eigen::Matrix2d;

/// One observation of a landmark by one camera.
struct Observation {
  int64_t t_ns = 0;          ///< stamp of the frame
  int keyframe = -1;         ///< index into Window::keyframes in the backward pass; -1 for a tracked frame
  int camera = 0;            ///< 0 (cam0, left) or 1 (cam1)
  Vec2 uv = Vec2::Zero();    ///< measured pixel (distorted; pixel centres at integers)
  Vec3 bearing_c = Vec3::UnitZ();  ///< unit bearing of uv in the camera frame (undistorted)
  /// Current estimate of the observing camera's pose (camera -> world). In a landmark's observation
  /// list it is the estimate of the last re-weighting (before the BA in the forward pass, after it in
  /// the backward pass).
  SE3 T_w_c;
  bool stereo = false;       ///< the feature was matched in both cameras in this frame
  QualitySignals quality;    ///< the frontend's signals (NaN where absent)
  /// Backward pass only: projection of the optimized landmark minus uv, px (NaN in the forward pass).
  Vec2 residual_px = Vec2::Constant(std::numeric_limits<double>::quiet_NaN());
  /// Backward pass only: whether the window kept it as an inlier after the BA.
  bool inlier = true;
};

/// A landmark: the frontend's track id, its world position and its observations in the window.
struct Landmark {
  std::uint64_t id = 0;
  Vec3 p_w = Vec3::Zero();
  std::vector<Observation> observations;
  /// World-frame covariance (m^2) from the solver: in the backward pass, when the learner asks for it
  /// (UncertaintyLearner::wants_landmark_covariances); has_covariance false otherwise, and always in
  /// the forward pass (a learner keeps what it learned by landmark id).
  Mat3 covariance_w = Mat3::Zero();
  bool has_covariance = false;
};

/// The stereo rig: camera models and extrinsics T_b_c (camera -> body).
struct Rig {
  std::shared_ptr<const CameraModel> camera[2];
  SE3 T_b_c[2];
};

struct WindowKeyframe {
  int64_t t_ns = 0;
  SE3 T_w_b;  ///< optimized body pose; camera c is at T_w_b * rig.T_b_c[c]
};

/// The optimized window after a BA (the backward pass).
struct Window {
  const Rig* rig = nullptr;
  std::vector<WindowKeyframe> keyframes;
  std::vector<Landmark> landmarks;
};

/// The forward pass: one observation to weight, with its landmark (current estimate and its
/// observations in the window so far) and the camera pose it is seen from (current estimate).
struct ObservationQuery {
  const Landmark& landmark;
  const Observation& observation;
  const SE3& T_w_c;
  const CameraModel& camera;
  /// The rig (for the camera models of the landmark's other observations); null only in hand-made queries.
  const Rig* rig = nullptr;
};

class UncertaintyLearner {
 public:
  virtual ~UncertaintyLearner() = default;
  /// The registered name.
  virtual std::string name() const = 0;
  /// Forward: the information (1/px^2) of one observation; symmetric positive definite and finite for
  /// every input. Called from the tracking and the mapping threads at once (hence const), never while
  /// update() runs.
  virtual Mat2 information(const ObservationQuery& query) const = 0;
  /// Forward for all observations of one landmark at once (the window's re-weighting): out[k] is the
  /// information of landmark.observations[k] (its camera in rig, its pose T_w_c), and must equal what
  /// information() returns for it. The default asks information() for each; a learner whose work is
  /// per landmark (one covariance shared by all views) overrides it to do that work once.
  virtual void landmark_information(const Landmark& landmark, const Rig& rig, std::vector<Mat2>* out) const;
  /// Backward: the optimized window after each BA.
  virtual void update(const Window& window) { (void)window; }
  /// False if update() does nothing (the estimator then skips building the window for it).
  virtual bool wants_updates() const { return true; }
  /// True if update() wants each landmark's solver covariance in the window (one extra factorization
  /// per BA).
  virtual bool wants_landmark_covariances() const { return false; }
  /// How many times the estimator alternates the passes inside one BA (the paper's Algorithm 2):
  /// 1 is solve, update(); n > 1 re-weights with what update() learned and solves again, n times.
  virtual int alternations() const { return 1; }
  /// The estimator starts again (a restart after a failure): what was learned about landmarks in
  /// the old world frame no longer applies. What does not depend on the frame (pixel noise) may stay.
  virtual void reset() {}
};

/// What a learner may be given besides its options. Truth exists for simulated sequences only.
class ObservationTruth {
 public:
  virtual ~ObservationTruth() = default;
  /// The true projection (px) of the scene point that `landmark` stands for into the camera, pose and
  /// stamp of `observation`; nullopt where unknown (the point is not on a surface, or out of view).
  virtual std::optional<Vec2> true_pixel(const Landmark& landmark, const Observation& observation) const = 0;
  /// The true world position of the scene point `landmark` stands for (the simulator's world frame).
  virtual std::optional<Vec3> true_point(const Landmark& landmark) const = 0;
  /// True for the observation that defines the landmark's true point (its true error is zero by
  /// construction; a calibration check leaves it out).
  virtual bool is_reference(const Landmark& landmark, const Observation& observation) const = 0;
};

struct LearnerContext {
  /// Set by `sulvio run` on a simulated folder (mav0/sim/); null on real data.
  std::shared_ptr<const ObservationTruth> truth;
};

}  // namespace sulvio::learning
