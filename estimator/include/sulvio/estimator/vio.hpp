// The stereo visual-inertial odometry: the frontend, the initializer, the per-frame tracking and the
// sliding-window mapping, composed. The only place that knows all of them.
//
// Per frame (process): the frontend tracks the features (with the gyro rotation since the previous
// frame as its prediction); before initialization the initializer gets the frame; afterwards the
// tracker gives the pose, the keyframe policy decides, and a keyframe goes to the window. Mapping
// runs on its own thread, and its results (a new map for tracking, finished keyframes, diagnostics)
// are picked up at the start of the next frame; with EstimatorOptions::deterministic the window runs
// in the caller's thread right away, so the output depends on the input only.
//
// A restart (IMU gap beyond ImuOptions::max_gap_s, tracking lost for lost_frames_to_reset frames, a
// failed or diverged window BA: MappingOptions::divergence_*) clears the window and initializes again;
// the new world frame is placed (position and yaw) where the last map sees the new segment's newest
// keyframe (P3P against the landmarks the frontend still tracks), or else at the last good pose
// (carried by the IMU, but after a divergence), so the trajectory continues.
#pragma once

#include <condition_variable>
#include <deque>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <thread>
#include <vector>

#include "sulvio/core/calibration.hpp"
#include "sulvio/core/image.hpp"
#include "sulvio/estimator/imu_buffer.hpp"
#include "sulvio/estimator/initializer.hpp"
#include "sulvio/estimator/options.hpp"
#include "sulvio/estimator/tracker.hpp"
#include "sulvio/estimator/types.hpp"
#include "sulvio/estimator/window.hpp"
#include "sulvio/frontend/stereo_frontend.hpp"
#include "sulvio/learning/learner.hpp"

namespace sulvio::estimator {

class VioSystem {
 public:
  /// Throws std::invalid_argument for invalid options or an unknown learner (with the reason).
  /// context: what the learner may use besides its options (the truth API on simulated folders).
  VioSystem(const EstimatorOptions& options, const CameraCalibration& cam0, const CameraCalibration& cam1, const ImuCalibration& imu,
            const learning::LearnerContext& context = {});
  /// With a learner the caller made (e.g. wrapped to record what it returns); options.learner is not
  /// used, and learner_options() is empty.
  VioSystem(const EstimatorOptions& options, const CameraCalibration& cam0, const CameraCalibration& cam1, const ImuCalibration& imu,
            std::unique_ptr<learning::UncertaintyLearner> learner);
  ~VioSystem();
  VioSystem(const VioSystem&) = delete;
  VioSystem& operator=(const VioSystem&) = delete;

  /// IMU samples, in time order; all samples up to at least the frame's stamp must be added before
  /// process(). Out-of-order or non-finite samples are refused (false).
  bool add_imu(const ImuSample& s);
  /// One stereo frame. Frames must come in increasing time.
  FrameResult process(int64_t t_ns, const GrayImage& cam0, const GrayImage& cam1);
  /// A frame that could not be read: tracking forgets the previous image (the next frame re-detects).
  void skip_frame(int64_t t_ns);

  /// What happened since the last call (finished keyframes in time order, window diagnostics,
  /// events to log).
  std::vector<FinishedKeyframe> take_finished_keyframes();
  std::vector<WindowDiagnostics> take_diagnostics();
  std::vector<EstimatorEvent> take_events();
  /// Wait for the mapping thread; the keyframes still in the window become finished.
  void finish();

  bool initialized() const { return state_ == State::kRunning; }
  std::optional<int64_t> initialized_at_ns() const { return initialized_at_; }
  int restarts() const { return restarts_; }
  const learning::UncertaintyLearner& learner() const { return *learner_; }
  const std::map<std::string, std::string>& learner_options() const { return learner_options_; }
  /// For tests: drop the marginal prior at every marginalization (mutation check of the end-to-end bounds).
  void set_drop_marginal_prior(bool drop) { drop_prior_ = drop; }
  /// Every window problem before its first solve of a keyframe, on the mapping thread (set before
  /// the first frame).
  void set_window_recorder(WindowRecorder recorder) { recorder_ = std::move(recorder); }

 private:
  struct MadeLearner {
    std::unique_ptr<learning::UncertaintyLearner> learner;
    std::map<std::string, std::string> effective;
  };
  VioSystem(const EstimatorOptions& options, const CameraCalibration& cam0, const CameraCalibration& cam1, const ImuCalibration& imu,
            MadeLearner made);
  enum class State { kInitializing, kRunning };
  struct MapOutput {
    WindowResult result;
    std::uint64_t seq;
  };
  void start_window(const Initializer::Result& init, int64_t t_ns);
  void send_keyframe(KeyframeInput in);
  /// The frame at `state` becomes a keyframe: the tracking reference, the keyframe policy's record,
  /// the window's input. `tracked`: map landmarks it sees (for the policy). Returns the ms spent.
  double make_keyframe(const NavState& state, const std::vector<FeatureObservation>& features, int tracked);
  void apply_map_outputs();
  void handle(const WindowResult& r, std::uint64_t seq);
  /// carry_state false (a diverged window): the new segment is not placed by the last good state
  /// carried by the IMU, whose velocity and biases came from that window.
  void restart(int64_t t_ns, const std::string& why, bool carry_state = true);
  void mapping_loop();
  void stop_mapping();
  std::optional<Mat3> gyro_rotation_c0(int64_t t0_ns, int64_t t1_ns, const Vec3& b_g) const;
  void event(int64_t t, EstimatorEvent::Level l, std::string m);
  /// Warns (once) when the stereo matches fail the epipolar check far more often than on good data.
  void check_stereo(const FrameRecord& rec);
  struct StereoWatch {
    static constexpr int kFrames = 40;
    static constexpr double kWarnShare = 0.25;
    int frames = 0;
    std::size_t tried = 0, epipolar = 0;
    bool warned = false;
  } stereo_watch_;

  EstimatorOptions o_;
  std::shared_ptr<learning::Rig> rig_;
  ImuNoise noise_;
  std::map<std::string, std::string> learner_options_;  ///< before learner_: its constructor fills it
  std::unique_ptr<learning::UncertaintyLearner> learner_;
  std::shared_mutex learner_mutex_;
  StereoFrontend frontend_;
  ImuBuffer imu_;
  Initializer initializer_;
  std::unique_ptr<Tracker> tracker_;
  std::unique_ptr<SlidingWindow> window_;

  State state_ = State::kInitializing;
  std::optional<int64_t> initialized_at_;
  std::optional<NavState> last_good_;      ///< last tracked state (restarts continue from it)
  std::shared_ptr<const MapSnapshot> last_map_;  ///< the map before a restart (the next segment is placed against it)
  std::optional<int64_t> prev_frame_ns_;   ///< previous frame the frontend tracked from (reset by a skipped frame)
  std::optional<int64_t> last_frame_ns_;   ///< last frame given, skipped ones included (IMU gaps, time order)
  std::uint64_t next_seq_ = 1;
  std::vector<FeatureObservation> last_kf_features_;
  int64_t last_kf_ns_ = 0;
  int tracked_at_kf_ = 0;
  NavState last_kf_state_;
  int lost_frames_ = 0;
  bool carry_state_ = true;  ///< false after a diverged window's restart, until the next start
  int no_imu_frames_ = 0;  ///< frames in a row without IMU samples around them
  int restarts_ = 0;
  bool drop_prior_ = false;
  WindowRecorder recorder_;

  std::vector<FinishedKeyframe> finished_;
  std::vector<WindowDiagnostics> diagnostics_;
  std::vector<EstimatorEvent> events_;

  // Mapping thread.
  std::thread mapper_;
  std::mutex map_m_;
  std::condition_variable map_cv_, map_done_cv_;
  std::deque<KeyframeInput> map_in_;
  std::deque<MapOutput> map_out_;
  bool map_busy_ = false, map_stop_ = false;
};

}  // namespace sulvio::estimator
