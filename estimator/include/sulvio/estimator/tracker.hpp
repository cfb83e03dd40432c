// The tracking pipeline: a pose for every frame, from the IMU prediction and the window's landmarks.
//
// The reference is the newest keyframe's state from the last window BA, with its 15x15 covariance
// (pose [rho; theta], velocity, [b_g; b_a]). The IMU preintegrated from it (Forster et al., at the
// reference biases) predicts the frame's state, and its covariance follows to first order:
//   R_j = R_k dR,   p_j = p_k + v_k dt + g dt^2/2 + R_k dp,   v_j = v_k + g dt + R_k dv,
//   d theta_j = dR' d theta_k + J_Rbg d b_g + n_theta
//   d rho_j   = R_j' (R_k d rho_k - R_k [dp]x d theta_k + dt d v_k + R_k (dp/db) d b + R_k n_p)
//   d v_j     = -R_k [dv]x d theta_k + d v_k + R_k (dv/db) d b + R_k n_v
// (right perturbations of SE3 as the solver's, n the preintegration noise). The pose is then refined
// against the landmarks it sees (pose-only reprojection factors with the learner's information and a
// Huber loss) under that prior (Se3PriorFactor with the predicted 6x6 covariance); observations past
// the chi^2 gate are removed and the pose solved again. The velocity follows the pose by Gaussian
// conditioning on the predicted joint covariance: v = v^ + S_vT S_TT^-1 (T^-1 T^). With too few
// inliers, a P3P RANSAC (rotation prior from the prediction) re-localizes; failing that, the frame
// keeps the IMU prediction.
#pragma once

#include <memory>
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

  /// Start from a reference state (the initialization) and its covariance.
  void set_reference(std::uint64_t seq, const NavState& ref, const Mat15& covariance);
  /// A new keyframe from the last tracked frame: it becomes the reference, with the covariance of the
  /// last prediction (pose, velocity) and the biases' (until the window's BA replaces both).
  void rebase(std::uint64_t seq, const NavState& state);
  /// A window BA finished: new landmarks, and a new reference if it is the keyframe tracking started
  /// from; if it is an older one (mapping lags behind), the correction it brings to that keyframe is
  /// applied to the reference.
  void set_map(std::shared_ptr<const MapSnapshot> map, const Mat15& newest_covariance);
  const MapSnapshot* map() const { return map_.get(); }
  const std::shared_ptr<const MapSnapshot>& map_ptr() const { return map_; }
  std::uint64_t reference_seq() const { return ref_seq_; }
  const NavState& reference() const { return ref_; }

  /// IMU prediction of the state at t_ns (extends the preintegration from the reference).
  NavState predict(int64_t t_ns, const ImuBuffer& imu, Eigen::Matrix<double, 9, 9>* covariance = nullptr);
  /// Track one frame.
  TrackingOutput track(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu);

 private:
  struct Match {
    const learning::Landmark* lm;
    const FeatureObservation* f;
  };
  bool optimize(int64_t t_ns, const std::vector<Match>& matches, const SE3& T_pred, const Eigen::Matrix<double, 6, 6>& cov_T, SE3* T,
                std::vector<std::uint64_t>* inlier_ids, int* inliers);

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
  std::uint64_t ref_seq_ = 0;
  NavState ref_;
  Mat15 ref_cov_ = Mat15::Identity();
  Eigen::Matrix<double, 9, 9> last_pred_cov_ = Eigen::Matrix<double, 9, 9>::Identity();
  std::unique_ptr<ImuPreintegration> pre_;  ///< from ref_.t_ns to pre_end_ns_
  int64_t pre_end_ns_ = 0;
  /// Poses of keyframes as tracking sent them (for the correction of a lagging map).
  std::unordered_map<std::uint64_t, SE3> sent_;
};

}  // namespace sulvio::estimator
