// sulvio run: the VIO over an EuRoC ASL folder (real or simulated), written as it goes:
//   trajectory.txt  frame-rate trajectory (TUM, body frame, nanosecond stamps), one line per frame
//   keyframes.txt   keyframe trajectory, each keyframe when it leaves the window (final)
//   frames.csv      per-frame status, counts and timings
//   config.yaml     the config in effect (every key, the learner's options with their defaults)
//   summary.json    counts, timing, and with ground truth the evaluation and the window NEES
// Ctrl-C stops after the current frame and writes everything.
#include <spdlog/spdlog.h>
#include <pthread.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <fstream>
#include <mutex>
#include <numeric>
#include <thread>

#include <nlohmann/json.hpp>

#include "common/json_io.hpp"
#include "common/files.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/config.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/metrics.hpp"
#include "sulvio/core/time.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/estimator/vio.hpp"
#include "sulvio/frontend/debug_draw.hpp"
#include "sulvio/frontend/image_stream.hpp"
#include "sulvio/learner_truth.hpp"
#include "sulvio/learning/registry.hpp"

namespace sulvio::tools {
namespace {

using nlohmann::ordered_json;

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

std::atomic<bool> g_stop{false};
extern "C" void on_sigint(int) { g_stop = true; }

struct RunArgs {
  std::string dataset, config, learner, out, json_name = "summary.json";
  bool deterministic = false;
  std::size_t frames = 0;
  double start_s = 0.0;
  bool progress = true;
  int opencv_threads = 1;
  std::vector<std::string> learner_options;  ///< KEY=VALUE, over the config's learner.options
  bool truth_calibration = false;
  std::string debug_dir;
  std::size_t debug_every = 20;
  std::string record_dir;       ///< --record-windows
  std::size_t record_every = 20;
};

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(std::lround(q * static_cast<double>(v.size() - 1)))];
}
double mean(const std::vector<double>& v) { return v.empty() ? std::nan("") : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size()); }

/// A text file written line by line and flushed, so that a stopped run keeps what it wrote.
class LineFile {
 public:
  explicit LineFile(const std::filesystem::path& p) : path_(p), f_(std::fopen(p.c_str(), "w")) {
    if (!f_) throw IoError(p, "cannot create the file");
  }
  ~LineFile() {
    if (f_) std::fclose(f_);
  }
  void write(const std::string& s) {
    if (std::fputs(s.c_str(), f_) < 0 || std::fflush(f_) != 0) throw IoError(path_, "cannot write (disk full?)");
  }

 private:
  std::filesystem::path path_;
  std::FILE* f_;
};

/// Images decoded ahead on their own thread (PNG decoding is a third of a frame's work), or in line.
class Prefetcher {
 public:
  struct Item {
    bool ok = false;
    std::size_t index = 0;
    StereoImages images;
    std::string error;
    double decode_ms = 0.0;
  };
  /// threaded false: each image is decoded on the calling thread when asked for (--deterministic:
  /// memory handed between threads would make the heap's layout, and with it Eigen's alignment
  /// peeling and the last digit, depend on the timing).
  Prefetcher(const EurocDataset& ds, std::size_t begin, std::size_t end, bool threaded) : stream_(ds), end_(end), threaded_(threaded) {
    stream_.seek(begin);
    if (threaded_) thread_ = std::thread([this] { loop(); });
  }
  ~Prefetcher() {
    if (!threaded_) return;
    {
      std::lock_guard<std::mutex> lk(m_);
      stop_ = true;
    }
    cv_.notify_all();
    thread_.join();
  }
  /// The next item; false at the end.
  bool next(Item* it) {
    if (!threaded_) return decode(it);
    std::unique_lock<std::mutex> lk(m_);
    cv_.wait(lk, [&] { return !q_.empty() || done_; });
    if (q_.empty()) return false;
    *it = std::move(q_.front());
    q_.pop_front();
    lk.unlock();
    cv_.notify_all();
    return true;
  }

 private:
  void loop() {
    pthread_setname_np(pthread_self(), "sulvio-decode");
    while (true) {
      {
        std::unique_lock<std::mutex> lk(m_);
        cv_.wait(lk, [&] { return stop_ || q_.size() < 4; });
        if (stop_) break;
      }
      Item it;
      if (!decode(&it)) break;
      {
        std::lock_guard<std::mutex> lk(m_);
        q_.push_back(std::move(it));
      }
      cv_.notify_all();
    }
    std::lock_guard<std::mutex> lk(m_);
    done_ = true;
    cv_.notify_all();
  }
  /// The next frame into *it (a decode error is an item with ok false); false at the end.
  bool decode(Item* it) {
    if (stream_.position() >= end_) return false;
    *it = Item{};
    it->index = stream_.position();
    const auto t0 = Clock::now();
    try {
      if (!stream_.next(&it->images)) return false;
      it->ok = true;
    } catch (const std::exception& e) {  // IoError names the file; anything else must not kill the thread
      it->error = e.what();
    }
    it->decode_ms = ms_since(t0);
    return true;
  }
  StereoImageStream stream_;
  std::size_t end_;
  bool threaded_;
  std::thread thread_;
  std::mutex m_;
  std::condition_variable cv_;
  std::deque<Item> q_;
  bool stop_ = false, done_ = false;
};

/// Ground-truth pose at t by interpolation on SE3 between the bracketing states (none if the
/// neighbours are more than 20 ms apart or t is outside).
std::optional<SE3> gt_pose_at(const std::vector<GroundTruthState>& gt, int64_t t) {
  const auto it = std::lower_bound(gt.begin(), gt.end(), t, [](const GroundTruthState& g, int64_t x) { return g.t_ns < x; });
  if (it == gt.end()) return std::nullopt;
  if (it->t_ns == t) return it->T_w_b;
  if (it == gt.begin()) return std::nullopt;
  const GroundTruthState& a = *(it - 1);
  const GroundTruthState& b = *it;
  if (b.t_ns - a.t_ns > 20'000'000) return std::nullopt;
  const double u = static_cast<double>(t - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
  return a.T_w_b.plus(u * b.T_w_b.minus(a.T_w_b));
}

std::string sequence_name(const std::filesystem::path& dataset) {
  std::filesystem::path p = std::filesystem::weakly_canonical(dataset);
  if (p.filename() == "mav0") p = p.parent_path();
  return p.filename().string();
}

ordered_json stats_json(const std::vector<double>& v) {
  return {{"count", v.size()},
          {"mean", mean(v)},
          {"median", percentile(v, 0.5)},
          {"p99", percentile(v, 0.99)},
          {"max", v.empty() ? std::nan("") : *std::max_element(v.begin(), v.end())}};
}

ordered_json calibration_json(const CalibrationStats& s, double ideal) {
  const double n = static_cast<double>(s.count);
  return {{"count", s.count},
          {"mean_nees", s.count ? s.nees_sum / n : std::nan("")},
          {"ideal", ideal},
          {"median_nees", s.median_nees()},
          {"median_ideal", ideal == 2.0 ? 1.386 : 2.366},
          {"within_95", s.count ? static_cast<double>(s.within95) / n : std::nan("")},
          {"true_variance", s.count ? s.true_var_sum / n : std::nan("")},
          {"claimed_variance", s.count ? s.claimed_var_sum / n : std::nan("")}};
}

/// Prints the calibration and returns it for the summary.
ordered_json write_calibration(const CalibrationRecorder::Result& r) {
  auto line = [](const char* what, const CalibrationStats& s, double ideal) {
    if (!s.count) return;
    const double n = static_cast<double>(s.count);
    std::printf("  %-34s NEES mean %6.2f (ideal %.0f) median %5.2f (%.2f), inside 95%%: %5.1f%%, claimed var %.4f, n %zu\n", what,
                s.nees_sum / n, ideal, s.median_nees(), ideal == 2 ? 1.386 : 2.366, 100.0 * static_cast<double>(s.within95) / n,
                s.claimed_var_sum / n, s.count);
  };
  std::printf("\n  calibration against the simulator's truth:\n");
  line("observations, window BA (px)", r.window, 2);
  line("observations, tracking (px)", r.tracking, 2);
  line("landmarks, solver covariance (m)", r.landmarks, 3);
  ordered_json j;
  j["window_observations"] = calibration_json(r.window, 2.0);
  j["tracking_observations"] = calibration_json(r.tracking, 2.0);
  j["landmarks"] = calibration_json(r.landmarks, 3.0);
  j["queries_without_truth"] = r.no_truth;
  j["window_by_claimed_sigma"] = ordered_json::array();
  for (std::size_t b = 0; b < r.window_by_sigma.size(); ++b) {
    const CalibrationStats& s = r.window_by_sigma[b];
    if (!s.count) continue;
    const double n = static_cast<double>(s.count);
    j["window_by_claimed_sigma"].push_back(
        {{"sigma_upper_px", b + 1 < r.window_by_sigma.size() ? CalibrationRecorder::kSigmaEdges[b] : std::nan("")},
         {"count", s.count},
         {"mean_nees", s.nees_sum / n},
         {"median_nees", s.median_nees()},
         {"within_95", static_cast<double>(s.within95) / n},
         {"rms_true_sigma_px", std::sqrt(s.true_var_sum / n)},
         {"claimed_sigma_px", std::sqrt(s.claimed_var_sum / n)}});
  }
  return j;
}

int run_vio(const RunArgs& a) {
  EurocOptions eo;
  eo.allow_missing_images = true;
  eo.drop_unsorted_rows = true;
  const EurocDataset ds = EurocDataset::open(a.dataset, eo);
  for (const auto& w : ds.warnings()) spdlog::warn("{}", w.str());
  if (ds.stereo_frames().empty()) throw IoError(a.dataset, "no stereo frames");

  estimator::EstimatorOptions opt = a.config.empty() ? estimator::EstimatorOptions{} : load_config(a.config);
  if (!a.learner.empty()) opt.learner.name = a.learner;
  for (const std::string& kv : a.learner_options) {
    const auto eq = kv.find('=');
    if (eq == std::string::npos || eq == 0) throw std::invalid_argument("--learner-option expects KEY=VALUE, got '" + kv + "'");
    opt.learner.options[kv.substr(0, eq)] = kv.substr(eq + 1);
  }
  if (a.deterministic) opt.deterministic = true;
  const bool has_gt = ds.has_groundtruth();
  if (has_gt) opt.mapping.window_covariance = true;  // the NEES check below

  const std::filesystem::path out = a.out.empty() ? std::filesystem::path("out/run") / sequence_name(a.dataset) : std::filesystem::path(a.out);
  std::filesystem::create_directories(out);
  // The pipeline is parallel by stages (decoding, tracking, mapping): OpenCV's own threads inside
  // the frontend would only compete with them on a two-core machine.
  set_frontend_threads(a.opencv_threads);
  // The simulator's truth, for learners that use it (oracle) and for --truth-calibration.
  std::shared_ptr<const SimulatedTruth> truth;
  if (std::filesystem::exists(ds.mav0() / "sim" / "scene.yaml")) {
    const auto t_load = Clock::now();
    truth = std::make_shared<SimulatedTruth>(std::make_shared<const sim::Simulation>(sim::Simulation::load(ds.mav0())));
    spdlog::info("simulated folder: the truth API is available to the learner ({:.0f} ms to load)", ms_since(t_load));
  } else if (a.truth_calibration) {
    throw IoError(ds.mav0() / "sim", "--truth-calibration needs a simulated folder (mav0/sim/scene.yaml is missing)");
  }
  learning::LearnerContext context;
  context.truth = truth;
  std::map<std::string, std::string> learner_effective;
  std::unique_ptr<learning::UncertaintyLearner> learner = learning::make_learner(opt.learner.name, opt.learner.options, &learner_effective, context);
  EllipseTap* tap = nullptr;
  if (!a.debug_dir.empty()) {
    std::filesystem::create_directories(a.debug_dir);
    auto t = std::make_unique<EllipseTap>(std::move(learner));
    tap = t.get();
    learner = std::move(t);
  }
  CalibrationRecorder* recorder = nullptr;
  if (a.truth_calibration) {
    auto r = std::make_unique<CalibrationRecorder>(std::move(learner), truth);
    recorder = r.get();
    learner = std::move(r);
  }
  estimator::VioSystem vio(opt, ds.cam0(), ds.cam1(), ds.imu_calibration(), std::move(learner));
  auto recorded = std::make_shared<std::atomic<int>>(0);
  if (!a.record_dir.empty()) {
    const std::filesystem::path dir = std::filesystem::absolute(a.record_dir);
    std::filesystem::create_directories(dir);
    // Full windows only (the ones a sliding window solves in steady state), every record_every-th.
    auto full = std::make_shared<std::size_t>(0);
    const int window_keyframes = opt.mapping.window_keyframes;
    const std::size_t every = a.record_every;
    const std::string source = a.dataset;
    vio.set_window_recorder([dir, full, window_keyframes, every, source, recorded](const estimator::WindowRecordInfo& info,
                                                                                  const solver::Problem& problem, const solver::Values& values) {
      if (info.keyframes <= window_keyframes || (*full)++ % every != 0) return;
      estimator::WindowRecordInfo i = info;
      i.source = source;
      char name[64];
      std::snprintf(name, sizeof name, "window_%06llu.txt", static_cast<unsigned long long>(info.keyframe_seq));
      try {
        write_atomic(dir / name, estimator::window_record_text(i, problem, values));
        ++*recorded;
      } catch (const std::exception& e) {
        spdlog::warn("could not record window {}: {}", name, e.what());
      }
    });
  }
  write_atomic(out / "config.yaml", config_to_yaml(opt, &learner_effective));
  spdlog::info("sulvio run: {} ({} stereo frames), learner {}, {} mode, output in {}", a.dataset, ds.stereo_frames().size(),
               opt.learner.name, opt.deterministic ? "deterministic (one thread)" : "two-thread", out.string());

  // Frames to run.
  const auto& frames = ds.stereo_frames();
  const int64_t t_first = frames.front().t_ns;
  std::size_t begin = 0;
  while (begin < frames.size() && dt_s(t_first, frames[begin].t_ns) < a.start_s) ++begin;
  const std::size_t end = a.frames ? std::min(frames.size(), begin + a.frames) : frames.size();
  if (begin >= end) throw IoError(a.dataset, "no frames after --start");

  LineFile traj(out / "trajectory.txt"), kfs(out / "keyframes.txt"), fcsv(out / "frames.csv");
  traj.write(kTumHeader);
  kfs.write(kTumHeader);
  fcsv.write("index,t_ns,status,features,stereo,matched,inliers,keyframe,decode_ms,frontend_ms,tracking_ms,mapping_ms,total_ms,keyframe_reason,parallax_px\n");

  g_stop = false;
  std::signal(SIGINT, on_sigint);
  const bool bar = a.progress && isatty(fileno(stderr));
  const auto& imu = ds.imu();
  std::size_t imu_next = 0;
  Trajectory est;
  std::vector<double> decode_ms, frontend_ms, tracking_ms, latency_ms, ba_ms, marg_ms;
  double learner_tracking_ms = 0.0, learner_window_ms = 0.0;  // the learner's forward and backward passes
  std::vector<double> decode_wait_ms, mapping_wait_ms;  // the main thread waiting for the other two
  std::vector<double> nees;
  std::unique_ptr<LineFile> wcsv;  // windows.csv: the window consistency check, one row per BA (with ground truth)
  std::size_t processed = 0, tracked = 0, imu_only = 0, skipped = 0, initializing = 0, keyframes = 0, unreadable = 0;
  const auto t_run = Clock::now();
  auto last_bar = Clock::now() - std::chrono::seconds(1);

  auto drain = [&] {
    for (const auto& e : vio.take_events()) {
      const std::string stamp = std::to_string(e.t_ns);
      if (e.level == estimator::EstimatorEvent::Level::kWarning) spdlog::warn("[{}] {}", stamp, e.message);
      else if (e.level == estimator::EstimatorEvent::Level::kInfo) spdlog::info("[{}] {}", stamp, e.message);
      else spdlog::debug("[{}] {}", stamp, e.message);
    }
    for (const auto& k : vio.take_finished_keyframes()) kfs.write(tum_line({k.t_ns, k.state.T_w_b}));
    for (const auto& d : vio.take_diagnostics()) {
      ba_ms.push_back(d.ba_ms);
      marg_ms.push_back(d.marginalization_ms);
      learner_window_ms += d.learner_forward_ms + d.learner_ms;
      if (!has_gt || d.covariance.isZero()) continue;
      const auto go = gt_pose_at(ds.groundtruth(), d.t_oldest_ns), gn = gt_pose_at(ds.groundtruth(), d.t_newest_ns);
      if (!go || !gn) continue;
      const SE3 rel_est = d.T_w_oldest.inverse() * d.T_w_newest, rel_gt = go->inverse() * *gn;
      const Vec6 e = rel_est.minus(rel_gt);
      Eigen::Matrix<double, 6, 12> J;
      J << -rel_est.inverse().adjoint(), Mat6::Identity();
      const Mat6 C = J * d.covariance * J.transpose();
      const Eigen::LDLT<Mat6> ldlt(C);
      if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) continue;
      nees.push_back(e.dot(ldlt.solve(e)));
      if (!wcsv) {
        wcsv = std::make_unique<LineFile>(out / "windows.csv");
        wcsv->write("t_oldest_ns,t_newest_ns,e_rho_x,e_rho_y,e_rho_z,e_theta_x,e_theta_y,e_theta_z,s_rho_x,s_rho_y,s_rho_z,s_theta_x,s_theta_y,s_theta_z,nees,"
                    "nees_rho,nees_theta,keyframes,landmarks,observations,iterations,ba_ms,setup_ms,solve_ms,outlier_ms,learner_ms,covariance_ms,"
                    "marginalization_ms,snapshot_ms\n");
      }
      char row[768];
      const Vec6 sd = C.diagonal().cwiseSqrt();
      const double nr = e.head<3>().dot(C.topLeftCorner<3, 3>().ldlt().solve(e.head<3>()));
      const double nt = e.tail<3>().dot(C.bottomRightCorner<3, 3>().ldlt().solve(e.tail<3>()));
      std::snprintf(row, sizeof row,
                    "%lld,%lld,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4f,%.4f,%.4f,%d,%d,%d,%d,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f,%.3f\n",
                    static_cast<long long>(d.t_oldest_ns), static_cast<long long>(d.t_newest_ns), e[0], e[1], e[2], e[3], e[4], e[5], sd[0], sd[1], sd[2],
                    sd[3], sd[4], sd[5], nees.back(), nr, nt, d.keyframes, d.landmarks, d.observations, d.iterations, d.ba_ms, d.setup_ms, d.solve_ms,
                    d.outlier_ms, d.learner_ms, d.covariance_ms, d.marginalization_ms, d.snapshot_ms);
      wcsv->write(row);
    }
  };

  {
    Prefetcher pf(ds, begin, end, /*threaded=*/!opt.deterministic);
    Prefetcher::Item item;
    while (!g_stop) {
      const auto t_wait = Clock::now();
      if (!pf.next(&item)) break;
      // In line (--deterministic) the decoding is not a wait.
      decode_wait_ms.push_back(opt.deterministic ? std::max(0.0, ms_since(t_wait) - item.decode_ms) : ms_since(t_wait));
      const int64_t t = frames[item.index].t_ns;
      // The IMU up to a little past the frame.
      while (imu_next < imu.size() && imu[imu_next].t_ns <= t + 10'000'000) vio.add_imu(imu[imu_next++]);
      ++processed;
      if (!item.ok) {
        spdlog::warn("{} (frame skipped)", item.error);
        vio.skip_frame(t);
        ++unreadable;
        fcsv.write(std::to_string(item.index) + "," + std::to_string(t) + ",unreadable,0,0,0,0,0,0,0,0,0,0,,\n");
        continue;
      }
      const estimator::FrameResult r = vio.process(t, item.images.cam0, item.images.cam1);
      decode_ms.push_back(item.decode_ms);
      if (tap) {
        std::vector<EllipseTap::Entry> entries = tap->take(t);
        if (!entries.empty() && (processed - 1) % a.debug_every == 0) {
          std::vector<PixelEllipse> ellipses;
          for (const auto& e : entries) ellipses.push_back({e.uv, e.omega.inverse()});
          EllipseDrawing d;
          d.caption = opt.learner.name + "  " + std::to_string(t) + "  " + std::to_string(ellipses.size()) + " tracked landmarks";
          write_ellipse_image(std::filesystem::path(a.debug_dir) / (std::to_string(t) + ".png"), item.images.cam0, ellipses, d);
        }
      }
      switch (r.status) {
        case estimator::FrameStatus::kTracking: ++tracked; break;
        case estimator::FrameStatus::kImuOnly: ++imu_only; break;
        case estimator::FrameStatus::kSkipped: ++skipped; break;
        case estimator::FrameStatus::kInitializing: ++initializing; break;
      }
      keyframes += r.keyframe;
      const bool has_pose = r.status == estimator::FrameStatus::kTracking || r.status == estimator::FrameStatus::kImuOnly;
      if (has_pose) {
        est.push_back({t, r.state.T_w_b});
        traj.write(tum_line(est.back()));
        frontend_ms.push_back(r.timings.frontend_ms);
        tracking_ms.push_back(r.timings.tracking_ms);
        learner_tracking_ms += r.timings.learner_ms;
        latency_ms.push_back(r.timings.frontend_ms + r.timings.tracking_ms + r.timings.mapping_ms);
      }
      char line[320], parallax[32] = "";  // an unknown parallax is an empty field
      if (std::isfinite(r.parallax_px)) std::snprintf(parallax, sizeof parallax, "%.3f", r.parallax_px);
      std::snprintf(line, sizeof line, "%zu,%lld,%s,%d,%d,%d,%d,%d,%.3f,%.3f,%.3f,%.3f,%.3f,%s,%s\n", item.index, static_cast<long long>(t),
                    estimator::to_string(r.status), r.features, r.stereo, r.matched, r.inliers, r.keyframe ? 1 : 0, item.decode_ms,
                    r.timings.frontend_ms, r.timings.tracking_ms, r.timings.mapping_ms, r.timings.total_ms, r.keyframe_reason, parallax);
      fcsv.write(line);
      drain();
      if (!opt.deterministic) mapping_wait_ms.push_back(r.timings.mapping_ms);
      if (bar && std::chrono::duration<double>(Clock::now() - last_bar).count() > 0.2) {
        last_bar = Clock::now();
        const double el = std::chrono::duration<double>(Clock::now() - t_run).count();
        const double fps = static_cast<double>(processed) / std::max(el, 1e-9);
        const double eta = static_cast<double>(end - begin - processed) / std::max(fps, 1e-9);
        std::fprintf(stderr, "\r  frame %zu/%zu  %.1f frames/s  ETA %d:%02d  %-12s", processed, end - begin, fps, static_cast<int>(eta) / 60,
                     static_cast<int>(eta) % 60, estimator::to_string(r.status));
      }
    }
  }
  vio.finish();
  drain();
  const double wall_s = std::chrono::duration<double>(Clock::now() - t_run).count();
  if (bar) std::fprintf(stderr, "\r%70s\r", "");
  if (g_stop) spdlog::warn("interrupted after {} frames; everything up to there is written", processed);
  std::signal(SIGINT, SIG_DFL);

  const double fps = static_cast<double>(processed) / wall_s;
  std::printf("sulvio run: %zu frames in %.2f s (%.1f frames/s), %zu keyframes, %d restarts\n", processed, wall_s, fps, keyframes, vio.restarts());
  std::printf("  frames: %zu tracked, %zu IMU-only, %zu initializing, %zu skipped, %zu unreadable\n", tracked, imu_only, initializing, skipped,
              unreadable);
  std::printf("  per frame (ms): decode %.2f (%s) | frontend median %.2f | tracking median %.2f p99 %.2f | latency median %.2f p99 %.2f\n",
              mean(decode_ms), opt.deterministic ? "in line" : "own thread", percentile(frontend_ms, 0.5), percentile(tracking_ms, 0.5), percentile(tracking_ms, 0.99),
              percentile(latency_ms, 0.5), percentile(latency_ms, 0.99));
  const double sum_dec = std::accumulate(decode_ms.begin(), decode_ms.end(), 0.0), sum_fe = std::accumulate(frontend_ms.begin(), frontend_ms.end(), 0.0),
               sum_tr = std::accumulate(tracking_ms.begin(), tracking_ms.end(), 0.0), sum_ba = std::accumulate(ba_ms.begin(), ba_ms.end(), 0.0),
               sum_mg = std::accumulate(marg_ms.begin(), marg_ms.end(), 0.0);
  const double sum_all = sum_dec + sum_fe + sum_tr + sum_ba + sum_mg;
  if (!opt.deterministic) {
    const double dw = std::accumulate(decode_wait_ms.begin(), decode_wait_ms.end(), 0.0), mw = std::accumulate(mapping_wait_ms.begin(), mapping_wait_ms.end(), 0.0);
    std::printf("  tracking thread waited %.1f%% of the run for images, %.1f%% for the mapping thread\n", 0.1 * dw / wall_s, 0.1 * mw / wall_s);
  }
  std::printf("  window: BA %.2f ms per keyframe (median %.2f, p99 %.2f), marginalization %.2f ms\n", mean(ba_ms), percentile(ba_ms, 0.5),
              percentile(ba_ms, 0.99), mean(marg_ms));
  std::printf("  time shares: decode %.1f%% | frontend %.1f%% | tracking %.1f%% | window BA %.1f%% | marginalization %.1f%%\n", 100 * sum_dec / sum_all,
              100 * sum_fe / sum_all, 100 * sum_tr / sum_all, 100 * sum_ba / sum_all, 100 * sum_mg / sum_all);
  const double learner_share = (learner_tracking_ms + learner_window_ms) / sum_all;
  std::printf("  learner %s: %.2f%% of the processing (forward in tracking %.1f ms, forward and backward in the window %.1f ms)\n",
              opt.learner.name.c_str(), 100 * learner_share, learner_tracking_ms, learner_window_ms);

  ordered_json j;
  j["dataset"] = a.dataset;
  j["sequence"] = sequence_name(a.dataset);
  j["learner"] = opt.learner.name;
  {
    // NAME, or NAME:KEY=VALUE,... with the options of the command line, by key (what `sulvio
    // report` groups by; the config's options are common to a sweep, and in config.yaml).
    std::map<std::string, std::string> given;
    for (const std::string& kv : a.learner_options) given[kv.substr(0, kv.find('='))] = kv.substr(kv.find('=') + 1);
    std::string label = opt.learner.name;
    for (const auto& [k, v] : given) label += (label == opt.learner.name ? ":" : ",") + k + "=" + v;
    j["learner_label"] = label;
  }
  if (truth) j["simulation"] = {{"preset", truth->simulation().preset().name}, {"seed", truth->simulation().seed()}};
  j["deterministic"] = opt.deterministic;
  j["frames"] = processed;
  j["frames_tracked"] = tracked;
  j["frames_imu_only"] = imu_only;
  j["frames_initializing"] = initializing;
  j["frames_skipped"] = skipped + unreadable;
  j["interrupted"] = g_stop.load();
  j["wall_s"] = wall_s;
  j["frames_per_s"] = fps;
  j["keyframes"] = keyframes;
  j["restarts"] = vio.restarts();
  if (!a.record_dir.empty()) j["recorded_windows"] = {{"dir", std::filesystem::absolute(a.record_dir).string()}, {"count", recorded->load()}};
  j["initialized_at_ns"] = vio.initialized_at_ns() ? ordered_json(*vio.initialized_at_ns()) : ordered_json(nullptr);
  ordered_json timing;
  timing["decode"] = stats_json(decode_ms);
  timing["frontend"] = stats_json(frontend_ms);
  timing["tracking"] = stats_json(tracking_ms);
  timing["latency"] = stats_json(latency_ms);
  timing["ba_per_keyframe"] = stats_json(ba_ms);
  timing["marginalization"] = stats_json(marg_ms);
  timing["wait_for_images"] = stats_json(decode_wait_ms);
  timing["wait_for_mapping"] = stats_json(mapping_wait_ms);
  timing["share"] = {{"decode", sum_dec / sum_all},
                     {"frontend", sum_fe / sum_all},
                     {"tracking", sum_tr / sum_all},
                     {"window_ba", sum_ba / sum_all},
                     {"marginalization", sum_mg / sum_all},
                     {"learner", learner_share}};
  timing["learner_tracking_total"] = learner_tracking_ms;
  timing["learner_window_total"] = learner_window_ms;
  j["timing_ms"] = timing;
  if (recorder) j["calibration"] = write_calibration(recorder->result());

  if (has_gt && est.size() >= 2) {
    Trajectory gt;
    for (const auto& g : ds.groundtruth()) gt.push_back({g.t_ns, g.T_w_b});
    std::printf("\n  evaluation against %s (%zu poses):\n", (ds.mav0() / "state_groundtruth_estimate0/data.csv").c_str(), gt.size());
    std::printf("  %-24s %10s %10s %10s %7s\n", "metric", "rmse", "median", "max", "n");
    ordered_json ev = ordered_json::object();
    for (AlignmentMode mode : {AlignmentMode::kSE3, AlignmentMode::kPosYaw}) {
      EvalOptions eo2;
      eo2.align = mode;
      eo2.rpe_distances_m = {1.0, 5.0};
      try {
        const EvalResult r = evaluate(gt, est, eo2);
        const std::string m = to_string(mode);
        std::printf("  %-24s %10.4f %10.4f %10.4f %7zu\n", ("ATE " + m + " [m]").c_str(), r.ate_m.rmse, r.ate_m.median, r.ate_m.max, r.ate_m.count);
        ev["ate_" + m + "_rmse_m"] = r.ate_m.rmse;
        ev["ate_" + m + "_max_m"] = r.ate_m.max;
        if (mode == AlignmentMode::kSE3) {
          std::printf("  %-24s %10.4f %10.4f %10.4f %7zu\n", "f2f trans [cm]", 100 * r.f2f_trans_m.rmse, 100 * r.f2f_trans_m.median,
                      100 * r.f2f_trans_m.max, r.f2f_trans_m.count);
          std::printf("  %-24s %10.4f %10.4f %10.4f %7zu\n", "f2f rot [deg]", r.f2f_rot_deg.rmse, r.f2f_rot_deg.median, r.f2f_rot_deg.max,
                      r.f2f_rot_deg.count);
          ev["f2f_trans_rmse_cm"] = 100 * r.f2f_trans_m.rmse;
          ev["f2f_rot_rmse_deg"] = r.f2f_rot_deg.rmse;
          ev["ate_rot_se3_rmse_deg"] = r.ate_rot_deg.rmse;
          ev["gt_length_m"] = r.gt_length_m;
          ev["pairs"] = r.pairs;
          // gt <- est, so that plots (tools/report/plots.py) draw the estimate where it was scored.
          const Mat3 R = r.alignment.R.matrix();
          ev["alignment_se3"] = {{"R", {R(0, 0), R(0, 1), R(0, 2), R(1, 0), R(1, 1), R(1, 2), R(2, 0), R(2, 1), R(2, 2)}},
                                 {"t", {r.alignment.t.x(), r.alignment.t.y(), r.alignment.t.z()}}};
          for (const RpeResult& p : r.rpe) {
            char name[64];
            std::snprintf(name, sizeof name, "RPE %g m trans [m]", p.distance_m);
            std::printf("  %-24s %10.4f %10.4f %10.4f %7zu\n", name, p.trans_m.rmse, p.trans_m.median, p.trans_m.max, p.trans_m.count);
            std::snprintf(name, sizeof name, "RPE %g m rot [deg]", p.distance_m);
            std::printf("  %-24s %10.4f %10.4f %10.4f %7zu\n", name, p.rot_deg.rmse, p.rot_deg.median, p.rot_deg.max, p.rot_deg.count);
            const std::string rpe = "rpe_" + std::to_string(static_cast<int>(p.distance_m)) + "m_";
            ev[rpe + "trans_rmse_m"] = p.trans_m.rmse;
            ev[rpe + "rot_rmse_deg"] = p.rot_deg.rmse;
          }
        }
      } catch (const std::invalid_argument& e) {
        spdlog::warn("evaluation ({}): {}", to_string(mode), e.what());
      }
    }
    j["eval"] = ev;
    if (!nees.empty()) {
      std::printf("  window consistency: relative pose oldest -> newest keyframe, mean NEES %.2f over %zu windows (ideal 6), median %.2f\n", mean(nees),
                  nees.size(), percentile(nees, 0.5));
      j["window_nees"] = {{"mean", mean(nees)}, {"median", percentile(nees, 0.5)}, {"count", nees.size()}, {"ideal", 6.0}};
    }
  }
  write_atomic(out / a.json_name, json_text(j));
  spdlog::info("wrote {}", (out / a.json_name).string());
  return g_stop ? 130 : 0;
}

}  // namespace

Action register_run(CLI::App& app) {
  auto a = std::make_shared<RunArgs>();
  app.add_option("dataset", a->dataset, "EuRoC ASL folder (the one holding mav0/, or mav0 itself), real or simulated")->required();
  app.add_option("--config", a->config, "YAML config (data/config/euroc.yaml lists every key); defaults without it");
  app.add_option("--learner", a->learner, "Uncertainty learner by name (overrides the config's learner.name)");
  app.add_option("--learner-option", a->learner_options, "KEY=VALUE for the learner (repeatable; over the config's learner.options)");
  app.add_option("--debug-images", a->debug_dir,
                 "Write cam0 images with each tracked landmark's pixel covariance ellipse from the learner (red reliable, blue uncertain) into DIR");
  app.add_option("--debug-every", a->debug_every, "With --debug-images: every N-th frame")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_flag("--truth-calibration", a->truth_calibration,
               "Simulated folders: compare every information the learner returns, and the window's landmark covariances, with the truth");
  app.add_option("--out", a->out, "Output folder (default out/run/<sequence>)");
  app.add_option("--record-windows", a->record_dir,
                 "Save window BA problems as they go to the solver (docs/estimator.md, 'Recorded windows'), for bench-solver --window");
  app.add_option("--record-every", a->record_every, "With --record-windows: every N-th full window")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_flag("--deterministic", a->deterministic, "One thread in a fixed order: the same input gives byte-identical output");
  app.add_option("--frames", a->frames, "Process at most N frames (0: all)");
  app.add_option("--start", a->start_s, "Start this many seconds after the first frame")->check(CLI::NonNegativeNumber);
  app.add_option("--opencv-threads", a->opencv_threads, "Threads OpenCV may use inside the frontend")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_flag("!--no-progress", a->progress, "No progress bar (it is off anyway when stderr is not a terminal)");
  return [a] { return run_vio(*a); };
}

}  // namespace sulvio::tools
