// The mapping pipeline: a sliding window of keyframes (pose, velocity, [b_g; b_a] each) and world-
// point landmarks, solved by bundle adjustment with stereo reprojection, preintegrated IMU and bias
// random-walk factors, and a marginal prior that keeps what the dropped keyframes knew.
//
// Per keyframe (add_keyframe):
//   1. new state variables from the tracking estimate; IMU factor and bias walk to the previous
//      keyframe (preintegrated at the previous keyframe's current bias estimate, re-integrated when
//      that estimate moves past the thresholds of ImuPreintegration::needs_reintegration);
//   2. observations of known landmarks; new landmarks from stereo (this keyframe's two views) or from
//      several keyframes for tracks never matched in stereo, each checked for depth, reprojection
//      error and parallax;
//   3. every reprojection gets its information from the learner (forward pass), whitened by L with
//      L'L = Omega, under a Huber loss;
//   4. LM, then observations beyond the chi^2 gate removed, LM again if any were; the learner's
//      backward pass sees the optimized window;
//   5. past window_keyframes, the oldest keyframe is marginalized (below).
//
// Gauge: until the first marginalization, priors on the first keyframe (position and yaw tight, roll
// and pitch and the biases as initialized) fix it; afterwards the marginal prior carries them.
//
// Marginalization of the oldest keyframe K0: the factors that touch its state (IMU and bias walk to
// K1, the previous marginal prior, the initial priors) and, for every landmark seen in K0 whose track
// has ended and that at least two keyframes observe (MappingOptions::marginalize_ended_tracks), all of
// that landmark's reprojections, are linearized at the current estimate; the landmarks are eliminated
// by the solver's Schur complement and K0's state by marginalize_information(): a first-estimate
// square-root prior on what remains (MarginalPrior). The other observations in K0 are dropped: their
// landmarks stay in the window with their newer observations (keeping them would tie the landmark to
// the prior and make the reduced system grow with every landmark).
#pragma once

#include <array>
#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <optional>
#include <shared_mutex>
#include <unordered_map>
#include <vector>

#include "sulvio/estimator/options.hpp"
#include "sulvio/estimator/types.hpp"
#include "sulvio/estimator/window_record.hpp"
#include "sulvio/factors/imu_preintegration.hpp"
#include "sulvio/factors/marginalization.hpp"
#include "sulvio/frontend/stereo_frontend.hpp"
#include "sulvio/learning/learner.hpp"
#include "sulvio/solver/solver.hpp"

namespace sulvio::estimator {

/// What the tracking pipeline needs from the window after a BA: the landmarks and the newest state.
struct MapSnapshot {
  std::uint64_t keyframe_seq = 0;  ///< sequence number of the newest keyframe
  NavState newest;                 ///< its optimized state
  std::unordered_map<std::uint64_t, learning::Landmark> landmarks;  ///< by feature id
  /// Optimized pose of every keyframe in the window, by sequence number.
  std::vector<std::pair<std::uint64_t, SE3>> keyframe_poses;
};

struct KeyframeInput {
  std::uint64_t seq = 0;      ///< increasing keyframe number
  NavState initial;           ///< initial estimate (tracking, or initialization)
  std::vector<FeatureObservation> features;
  /// IMU samples from (at or before) the previous keyframe's stamp to (at or after) this one.
  std::vector<ImuSample> imu;
  /// First keyframe of a segment: priors fix the gauge. velocity_prior: the start is at rest.
  bool first = false;
  bool at_rest = false;
};

struct WindowResult {
  bool ok = true;              ///< false: the BA failed (the estimator restarts)
  bool diverged = false;       ///< it failed as diverged (a state beyond the divergence bounds)
  WindowDiagnostics diagnostics;
  /// Covariance of the newest keyframe's [rho; theta; v; b_g; b_a] (the tracking prior's start);
  /// empty when the window's system was singular.
  std::optional<Eigen::Matrix<double, 15, 15>> newest_covariance;
  std::vector<FinishedKeyframe> finished;  ///< keyframes that left the window
  std::shared_ptr<const MapSnapshot> snapshot;
  std::vector<EstimatorEvent> events;
};

/// The marginalization step of the window, on its own: the factors `fold` of a problem linearized at
/// the values, the `landmarks` among their variables eliminated by the Schur complement, then the
/// variables `marginalize` out of what remains. Returns the prior over the other variables (their
/// ids in `kept`, in the prior's order), or null if nothing is left.
std::shared_ptr<MarginalPrior> marginalize_factors(const solver::Problem& problem, const solver::Values& values,
                                                   const std::vector<solver::FactorId>& fold, const std::vector<solver::VarId>& marginalize,
                                                   const std::vector<solver::VarId>& landmarks, std::vector<solver::VarId>* kept);

/// Called with every window problem right before its first solve of a keyframe (values at the
/// linearization point, weights from the learner): what `sulvio run --record-windows` saves.
using WindowRecorder = std::function<void(const WindowRecordInfo&, const solver::Problem&, const solver::Values&)>;

class SlidingWindow {
 public:
  /// learner and learner_mutex must outlive the window; update() is called under an exclusive lock,
  /// information() under a shared one.
  SlidingWindow(const EstimatorOptions& options, std::shared_ptr<const learning::Rig> rig, const ImuNoise& noise,
                learning::UncertaintyLearner* learner, std::shared_mutex* learner_mutex);
  ~SlidingWindow();

  WindowResult add_keyframe(const KeyframeInput& input);
  /// Every keyframe still in the window (the run ends).
  std::vector<FinishedKeyframe> finish();
  std::size_t size() const { return kfs_.size(); }
  std::size_t num_landmarks() const { return lms_.size(); }

  /// For tests: the problem and values (read-only).
  const solver::Problem& problem() const { return problem_; }
  const solver::Values& values() const { return values_; }
  /// Test hook: the variables of keyframe i (0 oldest) and whether a marginal prior exists.
  solver::VarId pose_var(std::size_t i) const { return kfs_[i].pose; }
  solver::VarId velocity_var(std::size_t i) const { return kfs_[i].vel; }
  solver::VarId bias_var(std::size_t i) const { return kfs_[i].bias; }
  bool has_marginal_prior() const { return prior_ >= 0; }
  /// Test hook: skip the marginal prior (drop the oldest keyframe's information) to check that the
  /// end-to-end bounds notice.
  void set_drop_marginal_prior(bool drop) { drop_prior_ = drop; }
  void set_recorder(WindowRecorder recorder) { recorder_ = std::move(recorder); }

 private:
  struct Obs {
    std::uint64_t kf;  ///< keyframe seq
    int cam;
    solver::FactorId factor;
  };
  struct Lm {
    std::uint64_t id = 0;
    solver::VarId var = -1;
    std::vector<Obs> obs;            ///< parallel to view.observations
    learning::Landmark view;
  };
  struct Kf {
    std::uint64_t seq = 0;
    int64_t t_ns = 0;
    solver::VarId pose = -1, vel = -1, bias = -1;
    std::shared_ptr<ImuPreintegration> pre;  ///< from the previous keyframe (null for the first)
    solver::FactorId imu = -1, walk = -1;
    std::vector<solver::FactorId> priors;  ///< gauge priors (first keyframe of a segment)
    std::vector<FeatureObservation> features;
  };
  struct Candidate {  ///< a track seen in keyframes but not yet triangulated
    std::vector<std::uint64_t> kf;
    std::vector<int> feature;  ///< index into that keyframe's features
  };

  NavState state_of(const Kf& k) const;
  const Kf* keyframe(std::uint64_t seq) const;
  SE3 T_w_c(const Kf& k, int cam) const;
  void add_imu_factors(Kf& k, const Kf& prev, const std::vector<ImuSample>& imu);
  void reintegrate_if_needed();
  void add_gauge_priors(Kf& k, bool at_rest);
  void add_observations(Kf& k);
  bool add_observation(Lm& lm, const Kf& k, int feature, int cam);
  bool try_stereo_landmark(const Kf& k, int feature);
  bool try_multiview_landmark(std::uint64_t id, Candidate& c);
  /// The learner's forward pass over every observation (their views refreshed first); returns the ms.
  double reweight();
  /// The first keyframe whose state is not finite or beyond MappingOptions' divergence bounds, or
  /// null; why: what was beyond.
  const Kf* diverged(std::string* why = nullptr) const;
  /// Both cameras' poses T_w_c of every keyframe, by keyframe seq, from the current values.
  struct CameraPoses {
    std::vector<std::uint64_t> seq;
    std::vector<std::array<SE3, 2>> T_w_c;
    /// Position of keyframe kf in the window (the order of kfs_, and of learning::Window::keyframes).
    int index_of(std::uint64_t kf) const;
    const SE3& of(std::uint64_t kf, int cam) const { return T_w_c[static_cast<std::size_t>(index_of(kf))][static_cast<std::size_t>(cam)]; }
  };
  CameraPoses camera_poses() const;
  /// f(Lm&) for every landmark, in the order of lms_, with the landmarks ahead fetched early: a
  /// pass over the window is bound by cache misses on the map's nodes and observation arrays.
  template <class F>
  void for_each_landmark(F&& f);
  /// A view of landmark lm (position, its observations' camera poses) from the current values.
  void refresh_view(const Lm& lm, const CameraPoses& poses, learning::Landmark* view) const;
  /// Observations beyond the chi^2 gate removed, then prune_landmarks(); returns how many. All are
  /// classified before the first removal, so that they read the solve's residuals.
  int remove_outliers();
  /// An observation's whitened squared residual and unwhitened residual at the current values: the
  /// solver's from its last linearization while that is valid (right after a solve), else evaluated.
  bool observation_chi2(solver::FactorId f, double* chi2, Vec2* raw) const;
  /// Landmarks no longer fixed (fewer than two keyframes and no stereo pair) removed.
  void prune_landmarks();
  void remove_observation(Lm& lm, std::size_t i);
  void remove_landmark(std::unordered_map<std::uint64_t, Lm>::iterator it);
  /// The learner's backward pass; returns the ms spent on landmark covariances for it (not the learner's time).
  double learner_backward();
  bool marginalize_oldest(std::vector<EstimatorEvent>* events);
  void compute_diagnostics(WindowResult* r);
  std::shared_ptr<const MapSnapshot> snapshot() const;

  EstimatorOptions o_;
  std::shared_ptr<const learning::Rig> rig_;
  ImuNoise noise_;
  Vec3 gravity_;
  learning::UncertaintyLearner* learner_;
  std::shared_mutex* learner_mutex_;
  std::shared_ptr<const solver::Loss> huber_;

  solver::Values values_;
  solver::Problem problem_;
  std::unique_ptr<solver::Solver> solver_;
  std::deque<Kf> kfs_;
  std::unordered_map<std::uint64_t, Lm> lms_;
  std::unordered_map<std::uint64_t, Candidate> candidates_;
  solver::FactorId prior_ = -1;
  bool drop_prior_ = false;
  WindowRecorder recorder_;
};

}  // namespace sulvio::estimator
