#include "sulvio/estimator/vio.hpp"

#include <pthread.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include "sulvio/core/assert.hpp"
#include "sulvio/core/geometry.hpp"
#include "sulvio/core/time.hpp"
#include "sulvio/estimator/keyframe_policy.hpp"
#include "sulvio/learning/registry.hpp"

namespace sulvio::estimator {
namespace {
using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

double yaw_of(const SO3& R) {
  const Mat3 m = R.matrix();
  return std::atan2(m(1, 0), m(0, 0));
}

ImuNoise scaled_noise(const ImuCalibration& c, const ImuOptions& o) {
  ImuNoise n = c.noise;
  n.gyro_noise_density *= o.noise_scale;
  n.accel_noise_density *= o.noise_scale;
  n.gyro_random_walk *= o.walk_scale;
  n.accel_random_walk *= o.walk_scale;
  return n;
}

std::shared_ptr<learning::Rig> make_rig(const CameraCalibration& c0, const CameraCalibration& c1) {
  auto r = std::make_shared<learning::Rig>();
  r->camera[0] = c0.model;
  r->camera[1] = c1.model;
  r->T_b_c[0] = c0.T_b_c;
  r->T_b_c[1] = c1.T_b_c;
  return r;
}

const EstimatorOptions& validated(const EstimatorOptions& o) {
  std::string why;
  if (!o.is_valid(&why)) throw std::invalid_argument(why);
  return o;
}
}  // namespace

const char* to_string(FrameStatus s) {
  switch (s) {
    case FrameStatus::kInitializing: return "initializing";
    case FrameStatus::kTracking: return "tracking";
    case FrameStatus::kImuOnly: return "imu-only";
    case FrameStatus::kSkipped: return "skipped";
  }
  return "?";
}

VioSystem::VioSystem(const EstimatorOptions& options, const CameraCalibration& cam0, const CameraCalibration& cam1, const ImuCalibration& imu,
                     const learning::LearnerContext& context)
    : VioSystem(options, cam0, cam1, imu, [&] {
        MadeLearner m;
        m.learner = learning::make_learner(validated(options).learner.name, options.learner.options, &m.effective, context);
        return m;
      }()) {}

VioSystem::VioSystem(const EstimatorOptions& options, const CameraCalibration& cam0, const CameraCalibration& cam1, const ImuCalibration& imu,
                     std::unique_ptr<learning::UncertaintyLearner> learner)
    : VioSystem(options, cam0, cam1, imu, MadeLearner{std::move(learner), {}}) {}

VioSystem::VioSystem(const EstimatorOptions& options, const CameraCalibration& cam0, const CameraCalibration& cam1, const ImuCalibration& imu,
                     MadeLearner made)
    : o_(validated(options)),
      rig_(make_rig(cam0, cam1)),
      noise_(scaled_noise(imu, options.imu)),
      learner_options_(std::move(made.effective)),
      learner_(std::move(made.learner)),
      frontend_(cam0, cam1, options.frontend),
      initializer_(options, rig_, noise_) {
  if (!learner_) throw std::invalid_argument("VioSystem: no learner given");
  if (!o_.deterministic) mapper_ = std::thread([this] { mapping_loop(); });
}

VioSystem::~VioSystem() { stop_mapping(); }

void VioSystem::event(int64_t t, EstimatorEvent::Level l, std::string m) { events_.push_back({t, l, std::move(m)}); }

void VioSystem::check_stereo(const FrameRecord& rec) {
  // A stereo pair that often fails the epipolar check means a wrong cam0-cam1 calibration (a rotation
  // about the baseline or the optical axis moves the epipolar lines); on good data it is a few
  // percent (simulated 1-3%, real V1_01 about 4% of the tried matches).
  StereoWatch& w = stereo_watch_;
  w.tried += rec.stereo_matches + rec.stereo_lost + rec.stereo_lr + rec.stereo_epipolar + rec.stereo_depth;
  w.epipolar += rec.stereo_epipolar;
  if (++w.frames < StereoWatch::kFrames) return;
  const double share = w.tried ? static_cast<double>(w.epipolar) / static_cast<double>(w.tried) : 0.0;
  if (share > StereoWatch::kWarnShare && !w.warned) {
    char buf[256];
    std::snprintf(buf, sizeof buf,
                  "stereo: %.0f%% of the cam0-cam1 matches of the last %d frames fail the epipolar check (normal: a few %%); "
                  "cam1's calibration (T_BS in cam1/sensor.yaml) may be wrong",
                  100.0 * share, StereoWatch::kFrames);
    event(rec.t_ns, EstimatorEvent::Level::kWarning, buf);
    w.warned = true;
  }
  w.frames = 0, w.tried = 0, w.epipolar = 0;
}

bool VioSystem::add_imu(const ImuSample& s) { return imu_.add(s); }

std::optional<Mat3> VioSystem::gyro_rotation_c0(int64_t t0_ns, int64_t t1_ns, const Vec3& b_g) const {
  if (t1_ns <= t0_ns || !imu_.covers(t0_ns, t1_ns)) return std::nullopt;
  ImuPreintegration pre(b_g, Vec3::Zero(), noise_);
  imu_.integrate(t0_ns, t1_ns, &pre);
  const Mat3 R_b_c = rig_->T_b_c[0].rotation_matrix();
  return R_b_c.transpose() * pre.delta_R().matrix() * R_b_c;
}

void VioSystem::skip_frame(int64_t t_ns) {
  // The frontend tracks the next frame from the last one it saw (its tracks and ids go on, so
  // tracking keeps its landmarks), with the gyro rotation over both intervals.
  event(t_ns, EstimatorEvent::Level::kWarning, "frame skipped: the next frame is tracked from the previous one");
}

// --- mapping thread ---------------------------------------------------------------------------------

void VioSystem::mapping_loop() {
  pthread_setname_np(pthread_self(), "sulvio-mapping");
  while (true) {
    KeyframeInput job;
    {
      std::unique_lock<std::mutex> lk(map_m_);
      map_cv_.wait(lk, [&] { return map_stop_ || !map_in_.empty(); });
      if (map_in_.empty()) return;  // stopping
      job = std::move(map_in_.front());
      map_in_.pop_front();
      map_busy_ = true;
    }
    map_done_cv_.notify_all();  // the queue has room again
    WindowResult r = window_->add_keyframe(job);
    {
      std::lock_guard<std::mutex> lk(map_m_);
      map_out_.push_back({std::move(r), job.seq});
      map_busy_ = false;
    }
    map_done_cv_.notify_all();
  }
}

void VioSystem::stop_mapping() {
  if (!mapper_.joinable()) return;
  {
    std::lock_guard<std::mutex> lk(map_m_);
    map_stop_ = true;
  }
  map_cv_.notify_all();
  mapper_.join();
}

void VioSystem::send_keyframe(KeyframeInput in) {
  if (o_.deterministic) {
    const std::uint64_t seq = in.seq;
    const WindowResult r = window_->add_keyframe(in);
    handle(r, seq);
    return;
  }
  std::unique_lock<std::mutex> lk(map_m_);
  // One keyframe may wait while the window works on another; beyond that tracking waits.
  map_done_cv_.wait(lk, [&] { return map_in_.empty(); });
  map_in_.push_back(std::move(in));
  lk.unlock();
  map_cv_.notify_one();
}

void VioSystem::apply_map_outputs() {
  if (o_.deterministic) return;
  std::deque<MapOutput> out;
  {
    std::lock_guard<std::mutex> lk(map_m_);
    out.swap(map_out_);
  }
  for (MapOutput& m : out) {
    if (state_ == State::kRunning) {
      handle(m.result, m.seq);
    } else {
      // After a restart the rest belongs to the old window: its finished keyframes are still final.
      for (const auto& f : m.result.finished) finished_.push_back(f);
    }
  }
}

void VioSystem::handle(const WindowResult& r, std::uint64_t seq) {
  for (const auto& e : r.events) events_.push_back(e);
  for (const auto& f : r.finished) finished_.push_back(f);
  if (!r.ok) {
    // The window's own warning says why (a failed solve, or a divergence).
    restart(r.events.empty() ? 0 : r.events.back().t_ns, r.events.empty() ? "the window BA failed" : r.events.back().message,
            /*carry_state=*/!r.diverged);
    return;
  }
  diagnostics_.push_back(r.diagnostics);
  (void)seq;
  if (tracker_ && r.snapshot) tracker_->set_map(r.snapshot, r.newest_covariance);
}

void VioSystem::restart(int64_t t_ns, const std::string& why, bool carry_state) {
  carry_state_ = carry_state;
  event(t_ns, EstimatorEvent::Level::kWarning, "restart: " + why + "; initializing again");
  if (!o_.deterministic) {
    std::unique_lock<std::mutex> lk(map_m_);
    map_done_cv_.wait(lk, [&] { return map_in_.empty() && !map_busy_; });
    for (MapOutput& m : map_out_)
      for (const auto& f : m.result.finished) finished_.push_back(f);
    map_out_.clear();
  }
  if (window_) {
    for (const auto& f : window_->finish()) finished_.push_back(f);
    window_.reset();
  }
  if (tracker_ && tracker_->map()) last_map_ = tracker_->map_ptr();
  tracker_.reset();
  initializer_.reset();
  {
    std::unique_lock<std::shared_mutex> lock(learner_mutex_);
    learner_->reset();
  }
  state_ = State::kInitializing;
  lost_frames_ = 0;
  ++restarts_;
}

void VioSystem::start_window(const Initializer::Result& init, int64_t t_ns) {
  window_ = std::make_unique<SlidingWindow>(o_, rig_, noise_, learner_.get(), &learner_mutex_);
  window_->set_drop_marginal_prior(drop_prior_);
  window_->set_recorder(recorder_);
  std::vector<Initializer::Keyframe> kfs = init.keyframes;
  if (last_good_) {
    // Continue the trajectory: the new world frame placed (position and yaw; gravity fixes the rest)
    // where the old map sees the newest keyframe, by P3P RANSAC against the landmarks the frontend
    // still tracks; failing that, at the last good pose.
    // The first of the new keyframes that the old map relocalizes (the oldest sees most of it).
    const NavState* x = &kfs.back().state;
    SE3 target = last_good_->T_w_b;
    std::string how = "at the last good pose";
    // Without the old map, at the last good state carried to the new keyframe by the IMU (the time
    // between, tracking lost and initializing, is seconds of motion), where the IMU is whole and
    // for at most kMaxCarryS: dead reckoning grows with the cube of the time, and a bias estimate
    // that a bad calibration spoiled carried 6 s put a segment 50 m off (scripts/faults).
    // Carried to the oldest new keyframe, the nearest in time.
    constexpr double kMaxCarryS = 3.0;
    const NavState* oldest = &kfs.front().state;
    if (carry_state_ && last_good_->t_ns < oldest->t_ns && static_cast<double>(oldest->t_ns - last_good_->t_ns) * 1e-9 <= kMaxCarryS &&
        imu_.covers(last_good_->t_ns, oldest->t_ns) && imu_.longest_gap_s(last_good_->t_ns, oldest->t_ns) <= o_.imu.max_gap_s) {
      x = oldest;
      ImuPreintegration pre(last_good_->b_g, last_good_->b_a, noise_);
      imu_.integrate(last_good_->t_ns, x->t_ns, &pre);
      const Vec3 g(0.0, 0.0, -o_.imu.gravity_m_s2);
      const double dt = pre.dt_s();
      const SE3& T0 = last_good_->T_w_b;
      target = SE3(T0.so3() * pre.delta_R(), T0.translation() + last_good_->v_w * dt + 0.5 * g * dt * dt + T0.so3() * pre.delta_p());
      char buf[96];
      std::snprintf(buf, sizeof buf, "at the last good state carried %.2f s by the IMU", dt);
      how = buf;
    }
    bool relocalized = false;
    for (std::size_t k = 0; last_map_ && k < kfs.size() && !relocalized; ++k) {
      std::vector<Vec3> pw, bc;
      for (const auto& f : kfs[k].features) {
        const auto it = last_map_->landmarks.find(f.id);
        if (it == last_map_->landmarks.end()) continue;
        pw.push_back(it->second.p_w);
        bc.push_back(Vec3(f.xy0.x(), f.xy0.y(), 1.0).normalized());
      }
      PnpOptions po;
      po.threshold_rad = o_.tracking.ransac_threshold_px / pixels_per_radian(*rig_->camera[0]);
      po.min_inliers = std::max(20, o_.tracking.min_inliers);
      PnpResult pr;
      if (pw.size() >= 20 && pnp_ransac(pw, bc, po, &pr)) {
        target = pr.T_c_w.inverse() * rig_->T_b_c[0].inverse();
        x = &kfs[k].state;
        how = "against the last map (P3P, " + std::to_string(pr.num_inliers) + " of " + std::to_string(pw.size()) + " landmarks)";
        relocalized = true;
      }
    }
    if (last_map_ && !relocalized) {
      std::size_t seen = 0;
      for (const auto& f : kfs.front().features) seen += last_map_->landmarks.count(f.id);
      how += " (the old map's landmarks in the first new keyframe: " + std::to_string(seen) + ")";
    }
    const SO3 Rz = SO3::exp(Vec3(0, 0, yaw_of(target.so3()) - yaw_of(x->T_w_b.so3())));
    const SE3 T_w_wn(Rz, target.translation() - Rz * x->T_w_b.translation());
    event(t_ns, EstimatorEvent::Level::kInfo, "the new segment is placed " + how);
    for (auto& k : kfs) {
      k.state.T_w_b = T_w_wn * k.state.T_w_b;
      k.state.v_w = Rz * k.state.v_w;
    }
  }
  WindowResult last;
  std::uint64_t seq = 0;
  for (std::size_t i = 0; i < kfs.size(); ++i) {
    KeyframeInput in;
    in.seq = seq = next_seq_++;
    in.initial = kfs[i].state;
    in.features = kfs[i].features;
    if (i > 0) in.imu = imu_.covering(kfs[i - 1].state.t_ns, kfs[i].state.t_ns);
    in.first = i == 0;
    in.at_rest = init.at_rest;
    last = window_->add_keyframe(in);
    for (const auto& e : last.events) events_.push_back(e);
    for (const auto& f : last.finished) finished_.push_back(f);
    if (!last.ok) {
      window_.reset();
      initializer_.reset();
      event(t_ns, EstimatorEvent::Level::kWarning, "initialization rejected: its first window BA failed; trying again");
      return;
    }
    diagnostics_.push_back(last.diagnostics);
  }
  tracker_ = std::make_unique<Tracker>(o_, rig_, noise_, learner_.get(), &learner_mutex_);
  tracker_->set_reference(seq, last.snapshot->newest, last.newest_covariance);
  tracker_->set_map(last.snapshot, last.newest_covariance);
  last_kf_features_ = kfs.back().features;
  last_kf_ns_ = kfs.back().state.t_ns;
  last_kf_state_ = last.snapshot->newest;
  // As tracking counts it later: landmarks of the window that this keyframe sees.
  tracked_at_kf_ = 0;
  for (const auto& f : last_kf_features_) tracked_at_kf_ += last.snapshot->landmarks.count(f.id) > 0;
  state_ = State::kRunning;
  lost_frames_ = 0;
  carry_state_ = true;
  if (!initialized_at_) initialized_at_ = t_ns;
  event(t_ns, EstimatorEvent::Level::kInfo, "initialized: " + init.message);
}

double VioSystem::make_keyframe(const NavState& state, const std::vector<FeatureObservation>& features, int tracked) {
  KeyframeInput in;
  in.seq = next_seq_++;
  in.initial = state;
  in.features = features;
  in.imu = imu_.covering(last_kf_ns_, state.t_ns);
  tracker_->rebase(in.seq, state);
  last_kf_features_ = features;
  last_kf_ns_ = state.t_ns;
  last_kf_state_ = state;
  tracked_at_kf_ = tracked;
  // Deterministic: the window's work; two threads: the time tracking waited for the mapping thread.
  const auto t_map = Clock::now();
  send_keyframe(std::move(in));
  return ms_since(t_map);
}

FrameResult VioSystem::process(int64_t t_ns, const GrayImage& cam0, const GrayImage& cam1) {
  const auto t_start = Clock::now();
  FrameResult res;
  res.t_ns = t_ns;
  apply_map_outputs();
  if (last_frame_ns_ && t_ns <= *last_frame_ns_) {
    res.status = FrameStatus::kSkipped;
    event(t_ns, EstimatorEvent::Level::kWarning, "frame not after the previous one: skipped");
    return res;
  }
  if (imu_.empty() || imu_.last_ns() < t_ns || imu_.first_ns() > t_ns) {
    // No pose without the IMU, but the frontend keeps tracking, so that its tracks (and the
    // landmarks they are) are still there when the IMU comes back.
    const FrameRecord rec = frontend_.process(t_ns, cam0, cam1, std::nullopt);
    check_stereo(rec);
    prev_frame_ns_ = last_frame_ns_ = t_ns;
    res.features = static_cast<int>(rec.features.size());
    res.stereo = static_cast<int>(rec.stereo_matches);
    res.timings.frontend_ms = rec.timings.total_ms;
    res.status = FrameStatus::kSkipped;
    // Said once for a run of such frames, and again when the IMU is back.
    if (no_imu_frames_++ == 0)
      event(t_ns, EstimatorEvent::Level::kWarning, "no IMU samples around this frame: no pose until they come (the images are still tracked)");
    res.timings.total_ms = ms_since(t_start);
    return res;
  }
  if (no_imu_frames_ > 0) {
    event(t_ns, EstimatorEvent::Level::kInfo, "IMU samples again after " + std::to_string(no_imu_frames_) + " frame(s) without them");
    no_imu_frames_ = 0;
  }
  if (last_frame_ns_) {
    // From the last frame seen, also across a skipped (unreadable) one: the IMU between must be whole.
    const double gap = imu_.longest_gap_s(*last_frame_ns_, t_ns);
    if (gap > o_.imu.max_gap_s) {
      char buf[128];
      std::snprintf(buf, sizeof buf, "IMU gap of %.3f s (more than %.3f s cannot be bridged)", gap, o_.imu.max_gap_s);
      if (state_ == State::kRunning) restart(t_ns, buf);
      else event(t_ns, EstimatorEvent::Level::kWarning, buf);
      initializer_.reset();
      // The images are fine: the frontend keeps its tracks (and ids), so the next segment can be
      // placed against the last map (start_window); only the gyro prediction is missing once.
      prev_frame_ns_.reset();
    } else if (gap > o_.imu.warn_gap_s) {
      char buf[128];
      std::snprintf(buf, sizeof buf, "IMU gap of %.3f s bridged by interpolation", gap);
      event(t_ns, EstimatorEvent::Level::kWarning, buf);
    }
  }
  const Vec3 bg = state_ == State::kRunning ? tracker_->reference().b_g : initializer_.gyro_bias();
  const std::optional<Mat3> R = prev_frame_ns_ ? gyro_rotation_c0(*prev_frame_ns_, t_ns, bg) : std::nullopt;
  const FrameRecord rec = frontend_.process(t_ns, cam0, cam1, R);
  check_stereo(rec);
  prev_frame_ns_ = last_frame_ns_ = t_ns;
  res.features = static_cast<int>(rec.features.size());
  res.stereo = static_cast<int>(rec.stereo_matches);
  res.timings.frontend_ms = rec.timings.total_ms;
  imu_.drop_before(t_ns - static_cast<int64_t>(kImuRetentionS * 1e9));

  if (state_ == State::kInitializing) {
    const Initializer::Result init = initializer_.add_frame(t_ns, rec.features, imu_);
    if (!init.ready) {
      if (!init.message.empty()) event(t_ns, EstimatorEvent::Level::kDebug, init.message);
      res.status = FrameStatus::kInitializing;
      res.timings.total_ms = ms_since(t_start);
      return res;
    }
    const auto t_map = Clock::now();
    start_window(init, t_ns);
    res.timings.mapping_ms = ms_since(t_map);
    if (state_ != State::kRunning) {
      res.status = FrameStatus::kInitializing;
      res.timings.total_ms = ms_since(t_start);
      return res;
    }
    res.status = FrameStatus::kTracking;
    res.state = last_kf_state_;
    res.keyframe = true;
    res.keyframe_reason = "initialized";
    res.matched = res.inliers = tracked_at_kf_;
    last_good_ = res.state;
    res.timings.total_ms = ms_since(t_start);
    return res;
  }

  const auto t_track = Clock::now();
  const TrackingOutput tr = tracker_->track(t_ns, rec.features, imu_);
  res.timings.tracking_ms = ms_since(t_track);
  res.timings.learner_ms = tr.learner_ms;
  res.matched = tr.matched;
  res.inliers = tr.inliers;
  res.state = tr.state;
  if (tr.relocalized) event(t_ns, EstimatorEvent::Level::kInfo, "tracking re-localized by P3P RANSAC");
  if (!tr.ok) {
    res.status = FrameStatus::kImuOnly;
    // Too few matches (the tracks were lost, not rejected): a keyframe at the IMU prediction lets the
    // window triangulate the new tracks, and tracking has landmarks again at the next frame.
    if (tr.matched < o_.tracking.min_inliers && dt_s(last_kf_ns_, t_ns) >= o_.keyframe.min_interval_s && res.stereo >= o_.tracking.lost_keyframe_min_stereo &&
        imu_.covers(last_kf_ns_, t_ns)) {
      event(t_ns, EstimatorEvent::Level::kInfo, "tracking found " + std::to_string(tr.matched) + " landmarks: a keyframe at the IMU prediction");
      res.timings.mapping_ms = make_keyframe(tr.state, rec.features, res.stereo);
      res.keyframe = true;
      res.keyframe_reason = "lost";
      if (state_ != State::kRunning) {  // its BA failed or diverged: restarted
        res.timings.total_ms = ms_since(t_start);
        return res;
      }
    }
    if (++lost_frames_ >= o_.tracking.lost_frames_to_reset) {
      restart(t_ns, "tracking lost for " + std::to_string(lost_frames_) + " frames");
    } else if (lost_frames_ == 1) {
      event(t_ns, EstimatorEvent::Level::kWarning,
            "too few visual inliers (" + std::to_string(tr.inliers) + " of " + std::to_string(tr.matched) + "): bridging by the IMU");
    }
    res.timings.total_ms = ms_since(t_start);
    return res;
  }
  res.status = FrameStatus::kTracking;
  lost_frames_ = 0;
  last_good_ = tr.state;

  // The rotation since the keyframe from the two poses in the same map: tracking's record of the
  // keyframe is its pose as the window solved it, or (two threads, before its own solve is back) as tracked,
  // moved with the window's corrections of older keyframes; this frame was tracked against the same
  // window's landmarks. The gyro's rotation drifts with the bias error (the euroc preset's bias
  // instability: 1.5-2 px per second at a standstill, a keyframe for time every 1-2 s); a pose made
  // before the window's corrections (the keyframe as it was sent) adds those, 1-2 px.
  const Mat3 R_b_c = rig_->T_b_c[0].rotation_matrix();
  const Mat3 R_cnow_ckf = R_b_c.transpose() * tr.state.T_w_b.rotation_matrix().transpose() * tracker_->keyframe_pose().rotation_matrix() * R_b_c;
  const double parallax = median_parallax_px(last_kf_features_, rec.features, R_cnow_ckf, pixels_per_radian(*rig_->camera[0]));
  const int tracked = static_cast<int>(tr.inlier_ids.size());
  const KeyframeDecision d = decide_keyframe(o_.keyframe, dt_s(last_kf_ns_, t_ns), parallax, tracked, tracked_at_kf_);
  res.parallax_px = parallax;
  if (d.make && imu_.covers(last_kf_ns_, t_ns)) {
    res.timings.mapping_ms = make_keyframe(tr.state, rec.features, tracked);
    res.keyframe = true;
    res.keyframe_reason = d.reason;
  }
  res.timings.total_ms = ms_since(t_start);
  return res;
}

std::vector<FinishedKeyframe> VioSystem::take_finished_keyframes() {
  apply_map_outputs();
  std::vector<FinishedKeyframe> out;
  out.swap(finished_);
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) { return a.t_ns < b.t_ns; });
  return out;
}

std::vector<WindowDiagnostics> VioSystem::take_diagnostics() {
  std::vector<WindowDiagnostics> out;
  out.swap(diagnostics_);
  return out;
}

std::vector<EstimatorEvent> VioSystem::take_events() {
  std::vector<EstimatorEvent> out;
  out.swap(events_);
  return out;
}

void VioSystem::finish() {
  if (!o_.deterministic && mapper_.joinable()) {
    std::unique_lock<std::mutex> lk(map_m_);
    map_done_cv_.wait(lk, [&] { return map_in_.empty() && !map_busy_; });
  }
  apply_map_outputs();
  stop_mapping();
  if (window_) {
    for (const auto& f : window_->finish()) finished_.push_back(f);
    window_.reset();
  }
}

}  // namespace sulvio::estimator
