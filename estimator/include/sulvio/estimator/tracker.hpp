// The tracking pipeline: a pose for every frame, from the IMU prediction and the window's landmarks.
//
// The reference is a state (pose [rho; theta], velocity, [b_g; b_a]) with its 15x15 covariance: the
// newest keyframe's from the window BA, or a tracked frame's. The IMU preintegrated from it (Forster
// et al., at the reference biases) predicts the frame's state, and its covariance follows to first
// order:
//   R_j = R_k dR,   p_j = p_k + v_k dt + g dt^2/2 + R_k dp,   v_j = v_k + g dt + R_k dv,
//   d theta_j = dR' d theta_k + J_Rbg d b_g + n_theta
//   d rho_j   = R_j' (R_k d rho_k - R_k [dp]x d theta_k + dt d v_k + R_k (dp/db) d b + R_k n_p)
//   d v_j     = -R_k [dv]x d theta_k + d v_k + R_k (dv/db) d b + R_k n_v
// (right perturbations of SE3 as the solver's, n the preintegration noise; each bias a random walk).
// The pose is then refined against the landmarks it sees (pose-only reprojection factors with the
// learner's information and a Huber loss) under that prior (Se3PriorFactor with the predicted 6x6
// covariance); observations past the chi^2 gate are removed and the pose solved again. The rest of
// the state follows the pose by Gaussian conditioning on the predicted joint covariance P: with
// G = P_xT P_TT^-1 and d = Log(T^^-1 T), x = x^ + G d and P+ = P - G (P_TT - S_TT) G' (S_TT the
// pose's covariance from the solve). Once the reference is older than
// TrackingOptions::reference_horizon_s, the tracked frame becomes the reference: a still camera makes
// a keyframe every few seconds, and 0.5 a t^2 of an accelerometer error the noise model does not know
// reached 1.2 m at 5 s. A window BA moves the reference by the correction it made to its keyframe.
// With too few inliers, a P3P RANSAC (rotation prior from the prediction) re-localizes; failing that,
// the frame keeps the IMU prediction and the reference stays where it was.
#pragma once

#include <memory>
#include <optional>
#include <shared_mutex>
#include <unordered_map>
#include <vector>

#include "sulvio/estimator/imu_buffer.hpp"
#include "sulvio/estimator/options.hpp"
#include "sulvio/estimator/types.hpp"
#include "sulvio/estimator/window.hpp"
#include "sulvio/learning/learner.hpp"

namespace sulvio::estimator {

using Mat15 = Eigen::Matrix<double, 15, 15>;

struct TrackingOutput {
  bool ok = false;             ///< false: the IMU prediction only
  NavState state;
  int matched = 0, inliers = 0;
  bool relocalized = false;    ///< RANSAC was needed
  double learner_ms = 0.0;     ///< time in the learner's forward pass
  std::vector<std::uint64_t> inlier_ids;
};

class Tracker {
 public:
  Tracker(const EstimatorOptions& options, std::shared_ptr<const learning::Rig> rig, const ImuNoise& noise,
          const learning::UncertaintyLearner* learner, std::shared_mutex* learner_mutex);

  /// Start from keyframe seq's state (the initialization) and its covariance. Without one (the
  /// window's system was singular): 1 m, 1 rad and 1 m/s per axis, and the biases held fixed.
  void set_reference(std::uint64_t seq, const NavState& ref, const std::optional<Mat15>& covariance);
  /// A new keyframe seq at `state`: the last tracked frame (already the reference), or an IMU
  /// prediction (then it becomes the reference, with the last prediction's covariance).
  void rebase(std::uint64_t seq, const NavState& state);
  /// A window BA finished: new landmarks, and the correction the BA brought to its newest keyframe
  /// (as tracking sent it, or as an earlier BA left it) moves the reference and the keyframes sent
  /// after it. The reference takes the BA's biases and the BA's covariance of that keyframe, carried
  /// to the reference's pose (if the reference is that keyframe itself, its whole state). Without a
  /// covariance the reference keeps its own.
  void set_map(std::shared_ptr<const MapSnapshot> map, const std::optional<Mat15>& newest_covariance);
  const MapSnapshot* map() const { return map_.get(); }
  const std::shared_ptr<const MapSnapshot>& map_ptr() const { return map_; }
  /// The keyframe tracking is attached to (the last sent) and its pose in tracking's frame.
  std::uint64_t keyframe_seq() const { return kf_seq_; }
  const SE3& keyframe_pose() const { return sent_.at(kf_seq_); }
  /// The state predictions start from, and its covariance.
  const NavState& reference() const { return ref_; }
  const Mat15& reference_covariance() const { return ref_cov_; }

  /// IMU prediction of the state at t_ns (extends the preintegration from the reference), and its
  /// 15x15 covariance (the biases' rows carried over).
  NavState predict(int64_t t_ns, const ImuBuffer& imu, Mat15* covariance = nullptr);
  /// Track one frame.
  TrackingOutput track(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu);

 private:
  struct Match {
    const learning::Landmark* lm;
    const FeatureObservation* f;
  };
  /// The pose-only solve; cov_post (optional): the pose's covariance at the solution.
  bool optimize(int64_t t_ns, const std::vector<Match>& matches, const SE3& T_pred, const Eigen::Matrix<double, 6, 6>& cov_T, SE3* T,
                std::vector<std::uint64_t>* inlier_ids, int* inliers, Eigen::Matrix<double, 6, 6>* cov_post = nullptr);
  /// Keyframe seq, sent at T_w_b, is the one tracking is attached to.
  void attach(std::uint64_t seq, const SE3& T_w_b);
  /// Make `state` the reference (the preintegration starts again at it).
  void restart_from(const NavState& state, const Mat15& covariance);

  EstimatorOptions o_;
  std::shared_ptr<const learning::Rig> rig_;
  ImuNoise noise_;
  Vec3 gravity_;
  const learning::UncertaintyLearner* learner_;
  std::shared_mutex* learner_mutex_;
  double learner_ms_ = 0.0;  ///< of the frame being tracked
  std::shared_ptr<const solver::Loss> huber_;
  double focal_px_ = 460.0;

  std::shared_ptr<const MapSnapshot> map_;
  std::uint64_t kf_seq_ = 0;
  NavState ref_;
  Mat15 ref_cov_ = Mat15::Identity();
  Mat15 last_pred_cov_ = Mat15::Identity();
  std::unique_ptr<ImuPreintegration> pre_;  ///< from ref_.t_ns to pre_end_ns_
  int64_t pre_end_ns_ = 0;
  /// Poses of the recent keyframes in tracking's frame: as sent, moved by the corrections of older
  /// keyframes since, or as the BA of their own left them.
  std::unordered_map<std::uint64_t, SE3> sent_;
};

}  // namespace sulvio::estimator
