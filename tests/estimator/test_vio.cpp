// The whole VIO end to end: a 20 s simulated MH_04 sequence written as an EuRoC folder and read back
// by the same reader as real data, in deterministic mode (byte-identical twice), with an ATE bound
// that the broken variants must fail (a wrong stereo extrinsic, the marginal prior dropped), the
// two-thread mode, and real EuRoC frames (a static start with the real IMU).
#include <catch2/catch.hpp>

#include <map>
#include <filesystem>
#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>
#include <utility>

#include "sim/simulation.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/metrics.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/estimator/vio.hpp"
#include "sulvio/frontend/image_stream.hpp"

using namespace sulvio;
using namespace sulvio::estimator;
namespace fs = std::filesystem;

namespace {

const fs::path kData = SULVIO_DATA_DIR;

/// 20 s of MH_04 (fast motion, landmarks come and go) from 20 s into the sequence (a moving start),
/// rendered once per test process into a folder of its own (ctest runs test cases in parallel
/// processes; `tag` names the folder).
const fs::path& sequence(const char* tag) {
  static std::map<std::string, fs::path> folders;  // one per tag, also when one process runs every test case
  const auto [it, fresh] = folders.try_emplace(tag);
  if (!fresh) return it->second;
  it->second = [tag] {
    const fs::path out = fs::path(SULVIO_TEST_TMP) / (std::string("vio_e2e_MH_04_20s_") + tag);
    std::vector<std::size_t> lines;
    const fs::path gt = kData / "euroc" / "MH_04_difficult" / "groundtruth_19s-41s.txt";
    sim::SimulationOptions o;
    o.start_s = 1.0;
    o.seconds = 20.0;
    o.seed = 2;
    o.preset = sim::preset("medium");
    sim::Simulation::create(read_trajectory(gt, &lines), gt, lines, kData / "euroc" / "calibration", o).write(out, /*overwrite=*/true);
    return out;
  }();
  return it->second;
}

struct Run {
  Trajectory est;
  std::string text;  ///< the trajectory as written (TUM lines)
  double ate_m = 1e9;
  int restarts = 0;
  std::size_t keyframes = 0;
  std::vector<std::pair<int64_t, std::string>> keyframe_reasons;  ///< each keyframe's stamp and why it was made
  std::optional<int64_t> initialized_at;
  std::vector<EstimatorEvent> events;
  double velocity_rmse = 0.0;      ///< m/s against the ground truth, over the tracked frames
  double accel_bias_error = 0.0;   ///< m/s^2, last frame
  double gyro_bias_error = 0.0;    ///< rad/s, last frame
  int windows = 0, windows_with_covariance = 0;  ///< BAs, and those whose window covariance exists
};

/// drop_imu: IMU samples for which it returns true are never given to the VIO (gaps); edit_images:
/// changes a frame's images before the VIO sees them (black frames, a mask).
Run run(const fs::path& folder, EstimatorOptions o, const std::function<void(CameraCalibration&)>& mutate_cam1 = {}, bool drop_prior = false,
        const std::function<bool(int64_t)>& drop_imu = {}, const std::function<void(StereoImages&)>& edit_images = {}) {
  EurocOptions eo;
  eo.allow_missing_images = true;
  const EurocDataset ds = EurocDataset::open(folder, eo);
  CameraCalibration cam1 = ds.cam1();
  if (mutate_cam1) mutate_cam1(cam1);
  o.mapping.window_covariance = true;
  VioSystem vio(o, ds.cam0(), cam1, ds.imu_calibration());
  vio.set_drop_marginal_prior(drop_prior);
  StereoImageStream stream(ds);
  StereoImages im;
  std::size_t next_imu = 0;
  Run r;
  std::vector<NavState> states;
  while (stream.next(&im)) {
    while (next_imu < ds.imu().size() && ds.imu()[next_imu].t_ns <= im.t_ns + 10'000'000) {
      const ImuSample& s = ds.imu()[next_imu++];
      if (!drop_imu || !drop_imu(s.t_ns)) vio.add_imu(s);
    }
    if (edit_images) edit_images(im);
    const FrameResult f = vio.process(im.t_ns, im.cam0, im.cam1);
    r.keyframes += f.keyframe;
    if (f.keyframe) r.keyframe_reasons.emplace_back(f.t_ns, f.keyframe_reason);
    for (const double x : {f.state.T_w_b.translation().x(), f.state.T_w_b.translation().y(), f.state.T_w_b.translation().z(), f.state.v_w.norm()})
      REQUIRE(std::isfinite(x));
    if (f.status == FrameStatus::kTracking || f.status == FrameStatus::kImuOnly) {
      r.est.push_back({f.t_ns, f.state.T_w_b});
      r.text += tum_line(r.est.back());
      states.push_back(f.state);
    }
    for (auto& e : vio.take_events()) r.events.push_back(e);
    for (const auto& d : vio.take_diagnostics()) ++r.windows, r.windows_with_covariance += !d.covariance.isZero();
  }
  vio.finish();
  r.restarts = vio.restarts();
  r.initialized_at = vio.initialized_at_ns();
  if (ds.has_groundtruth() && r.est.size() >= 2) {
    Trajectory gt;
    for (const auto& g : ds.groundtruth()) gt.push_back({g.t_ns, g.T_w_b});
    EvalOptions eo2;
    eo2.rpe_distances_m = {};
    const EvalResult ev = evaluate(gt, r.est, eo2);
    r.ate_m = ev.ate_m.rmse;
    // Velocities and biases against the truth at the same stamps (velocity rotated into the ground
    // truth's frame by the ATE alignment).
    double sq = 0.0;
    int n = 0;
    for (const NavState& x : states) {
      const auto it = std::lower_bound(ds.groundtruth().begin(), ds.groundtruth().end(), x.t_ns,
                                       [](const GroundTruthState& g, int64_t t) { return g.t_ns < t; });
      if (it == ds.groundtruth().end() || it->t_ns != x.t_ns) continue;
      sq += (ev.alignment.R * x.v_w - it->v_w).squaredNorm(), ++n;
      r.accel_bias_error = (x.b_a - it->b_a).norm();
      r.gyro_bias_error = (x.b_g - it->b_g).norm();
    }
    r.velocity_rmse = n ? std::sqrt(sq / n) : 1e9;
  }
  return r;
}

/// Whether an event of the run says `text`.
bool has(const Run& r, const char* text) {
  for (const auto& e : r.events)
    if (e.message.find(text) != std::string::npos) return true;
  return false;
}

EstimatorOptions deterministic() {
  EstimatorOptions o;
  o.deterministic = true;
  return o;
}

}  // namespace

TEST_CASE("VIO end to end: a 20 s simulated sequence, deterministic, and broken variants fail the bound", "[estimator][vio][sim]") {
  // The bound sits between the working system and its broken variants, measured below.
  constexpr double kAteBound = 0.008;
  const Run a = run(sequence("deterministic"), deterministic());
  INFO("ATE " << a.ate_m << " m over " << a.est.size() << " frames, " << a.keyframes << " keyframes; velocity " << a.velocity_rmse
                << " m/s, biases " << a.accel_bias_error << " m/s^2, " << a.gyro_bias_error << " rad/s");
  REQUIRE(a.initialized_at);
  CHECK(a.restarts == 0);
  CHECK(a.est.size() >= 370);  // 400 frames, about 20 to initialize
  // The gauge: every window after the first has its covariance (no solve is rank-deficient).
  CHECK(a.windows_with_covariance >= a.windows - 1);
  CHECK(a.ate_m < kAteBound);
  // Deterministic: the same input gives the same result. (Byte-identical across processes, which
  // `cli.run.simulated` checks; within one process Eigen's vectorized sums may start at another
  // element where the heap hands out differently aligned buffers, which moves the last digit.)
  const Run b = run(sequence("deterministic"), deterministic());
  REQUIRE(b.est.size() == a.est.size());
  double worst = 0.0;
  for (std::size_t i = 0; i < a.est.size(); ++i) {
    CHECK(a.est[i].t_ns == b.est[i].t_ns);
    worst = std::max(worst, (a.est[i].T_w_b.translation() - b.est[i].T_w_b.translation()).norm());
  }
  CHECK(worst < 1e-6);
  // cam1's extrinsic off by 0.5 degrees about its vertical axis: every stereo depth is biased.
  const Run wrong_extrinsic = run(sequence("deterministic"), deterministic(), [](CameraCalibration& c) {
    c.T_b_c = c.T_b_c * SE3(SO3::exp(Vec3(0.0, 0.5 * M_PI / 180.0, 0.0)), Vec3::Zero());
  });
  INFO("wrong extrinsic: ATE " << wrong_extrinsic.ate_m);
  CHECK(wrong_extrinsic.ate_m > kAteBound);
  // The marginal prior dropped at every marginalization: the window forgets what left it.
  const Run no_prior = run(sequence("deterministic"), deterministic(), {}, /*drop_prior=*/true);
  INFO("no marginal prior: ATE " << no_prior.ate_m << ", velocity " << no_prior.velocity_rmse << " m/s, biases " << no_prior.accel_bias_error
                                  << " m/s^2, " << no_prior.gyro_bias_error << " rad/s");
  // Its windows are gauge-free and singular, so its figures move with the last digits of any sum
  // (ATE 6.9 to 12.4 mm across builds that differ only in memory layout): the biases, which only the
  // prior carries from window to window, are the reliable sign.
  CHECK((no_prior.ate_m > kAteBound || no_prior.accel_bias_error > 3.0 * a.accel_bias_error));
  CHECK(no_prior.accel_bias_error > 2.0 * a.accel_bias_error);
  CHECK(no_prior.windows_with_covariance < no_prior.windows / 2);  // gauge-free windows are singular
}

TEST_CASE("VIO end to end: a still camera stays put (no keyframes for time alone while still)", "[estimator][vio][sim]") {
  // 12 s at one pose of MH_04 (the first of the shared span), preset euroc (its calibration and IMU
  // errors make the window's drift show): a static start, then nothing moves. A keyframe every 0.5 s
  // regardless (keyframe.still_parallax_px 0) marginalizes the oldest keyframe each time and drops
  // its observations of the tracks, all still alive: the window keeps only what the IMU chain knows
  // of its position, and wanders (measured in the preset's room: 22 keyframes and 221 mm from the
  // start within 12 s; with the rule 3 keyframes and 4.9 mm).
  static const fs::path dir = [] {
    const fs::path out = fs::path(SULVIO_TEST_TMP) / "vio_e2e_still_12s";
    const fs::path gt = out.string() + ".groundtruth.txt";
    const Trajectory mh04 = read_trajectory(kData / "euroc" / "MH_04_difficult" / "groundtruth_19s-41s.txt");
    REQUIRE(!mh04.empty());
    Trajectory still;
    for (int i = 0; i <= 200 * 12; ++i) still.push_back({mh04.front().t_ns + i * 5'000'000LL, mh04.front().T_w_b});
    write_tum(gt, still);
    std::vector<std::size_t> lines;
    sim::SimulationOptions o;
    o.seed = 1;
    o.preset = sim::preset("euroc");
    // In the preset's room around this one pose (6 m wide, its walls 2-3 m away). When tracking
    // predicted from the keyframe, 4.95 s back for a still camera, the prediction was 1.2 m off (its
    // covariance 0.15 m) and frame 219 kept 14 inliers of about 250: 56.7 mm from the start. From the
    // last tracked frame: 248 at least (docs/estimator.md, "After the room").
    sim::Simulation::create(read_trajectory(gt, &lines), gt, lines, kData / "euroc" / "calibration", o).write(out, /*overwrite=*/true);
    return out;
  }();
  auto wander = [](const Run& r) {
    double d = 0.0;
    for (const auto& p : r.est) d = std::max(d, (p.T_w_b.translation() - r.est.front().T_w_b.translation()).norm());
    return d;
  };
  constexpr double kBound = 0.025;  // m from the first tracked pose
  const Run a = run(dir, deterministic());
  INFO("still: " << a.keyframes << " keyframes, " << wander(a) * 1e3 << " mm from the start at most, ATE " << a.ate_m);
  REQUIRE(a.initialized_at);
  CHECK(a.restarts == 0);
  CHECK(a.est.size() >= 200);
  CHECK(a.keyframes <= 8);  // a keyframe every 0.5 s would make 22
  CHECK(wander(a) < kBound);
  // Only the keyframes still_max_interval_s allows: the parallax stays below still_parallax_px. With
  // the rotation since the keyframe from the gyro, the preset's bias instability (1.65e-3 rad/s, tau
  // 1 s) made 2 px within 1-3 s (5 keyframes, 8.5 mm); from the two poses it stays under 1 px. With
  // two threads too, where tracking's reference waits for the window's solve of it.
  auto only_still_keyframes = [](const Run& r) {
    REQUIRE(!r.keyframe_reasons.empty());
    CHECK(r.keyframe_reasons.front().second == "initialized");
    for (std::size_t k = 1; k < r.keyframe_reasons.size(); ++k) {
      const auto& [t_ns, reason] = r.keyframe_reasons[k];
      INFO("keyframe at " << (t_ns - *r.initialized_at) * 1e-9 << " s after the start: " << reason);
      CHECK(reason == "time");
      CHECK((t_ns - r.keyframe_reasons[k - 1].first) * 1e-9 >= 0.999 * deterministic().keyframe.still_max_interval_s);
    }
  };
  only_still_keyframes(a);
  EstimatorOptions two_threads = deterministic();
  two_threads.deterministic = false;
  const Run t = run(dir, two_threads);
  INFO("two threads: " << t.keyframes << " keyframes, " << wander(t) * 1e3 << " mm from the start at most");
  REQUIRE(t.initialized_at);
  CHECK(wander(t) < kBound);
  only_still_keyframes(t);
  // The failure the rule avoids. (A marginalization that kept the link of the tracks still alive,
  // as Basalt's does, would pass this too: then this check goes.)
  EstimatorOptions off = deterministic();
  off.keyframe.still_parallax_px = 0.0;
  const Run b = run(dir, off);
  INFO("keyframes for time while still: " << b.keyframes << " keyframes, " << wander(b) * 1e3 << " mm");
  CHECK(b.keyframes >= 20);
  CHECK(wander(b) > kBound);
}

TEST_CASE("VIO end to end with the learned weights: geometric, multiview (two alternations), quality", "[estimator][vio][sim][learning]") {
  for (const auto& [name, options] : std::vector<std::pair<std::string, std::map<std::string, std::string>>>{
           {"geometric", {}}, {"multiview", {{"alternations", "2"}}}, {"quality", {}}}) {
    EstimatorOptions o = deterministic();
    o.learner.name = name;
    o.learner.options = options;
    const Run r = run(sequence("learners"), o);
    INFO(name << ": ATE " << r.ate_m << " m, " << r.keyframes << " keyframes, " << r.restarts << " restarts");
    REQUIRE(r.initialized_at);
    CHECK(r.restarts == 0);
    CHECK(r.ate_m < 0.008);
  }
}

TEST_CASE("VIO end to end: the two-thread mode gives a trajectory as good", "[estimator][vio][sim]") {
  EstimatorOptions o;
  o.deterministic = false;
  const Run r = run(sequence("threads"), o);
  INFO("ATE " << r.ate_m);
  REQUIRE(r.initialized_at);
  CHECK(r.restarts == 0);
  CHECK(r.ate_m < 0.008);
}

TEST_CASE("VIO end to end: IMU gaps are bridged or restart the estimator, never NaN", "[estimator][vio][sim]") {
  const fs::path& seq = sequence("imu_gaps");
  const EurocDataset ds = EurocDataset::open(seq);
  const int64_t t0 = ds.stereo_frames().front().t_ns;
  // 50 ms without samples 8 s in: interpolated across, with a warning.
  const Run short_gap = run(seq, deterministic(), {}, false, [&](int64_t t) { return t > t0 + 8'000'000'000 && t < t0 + 8'050'000'000; });
  INFO("short gap: ATE " << short_gap.ate_m);
  CHECK(has(short_gap, "bridged by interpolation"));
  CHECK(short_gap.restarts == 0);
  CHECK(short_gap.ate_m < 0.008);
  // 0.8 s without samples: the estimator restarts, initializes again, and the trajectory goes on.
  const Run long_gap = run(seq, deterministic(), {}, false, [&](int64_t t) { return t > t0 + 8'000'000'000 && t < t0 + 8'800'000'000; });
  CHECK(has(long_gap, "restart: IMU gap"));
  CHECK(long_gap.restarts == 1);
  std::size_t after = 0;
  for (const auto& p : long_gap.est) after += p.t_ns > t0 + 11'000'000'000;
  CHECK(after > 150);  // tracked again within about 1.5 s of the gap
  std::string log;
  for (const auto& e : long_gap.events)
    if (e.level != EstimatorEvent::Level::kDebug) log += std::to_string(e.t_ns) + " " + e.message + "\n";
  INFO(log);
  INFO("long gap: ATE " << long_gap.ate_m);
  CHECK(has(long_gap, "placed against the last map"));
  CHECK(long_gap.ate_m < 0.05);  // the new segment placed where the old map sees it (measured 0.015 m)
}

TEST_CASE("VIO on real EuRoC frames: a static start with the real IMU, the pose stays put", "[estimator][vio][real]") {
  // The first 3 s of the real V1_01 (the MAV on the ground, motors running), every 4th frame of the
  // 95 real ones (5 Hz, 16 stereo pairs), with the real IMU: data/euroc/V1_01_real_5hz. The whole 95
  // frames are in the benchmark (docs/estimator.md).
  const Run r = run(kData / "euroc" / "V1_01_real_5hz", deterministic());
  std::string log;
  for (const auto& e : r.events) log += e.message + "\n";
  INFO(log);
  REQUIRE(r.initialized_at);
  CHECK(r.restarts == 0);
  REQUIRE(r.est.size() >= 10);
  bool static_start = false;
  for (const auto& e : r.events) static_start |= e.message.find("static start") != std::string::npos;
  CHECK(static_start);
  double worst_t = 0.0, worst_r = 0.0;
  for (const auto& p : r.est) {
    worst_t = std::max(worst_t, (p.T_w_b.translation() - r.est.front().T_w_b.translation()).norm());
    worst_r = std::max(worst_r, rotation_angle(p.T_w_b.so3(), r.est.front().T_w_b.so3()) * 180.0 / M_PI);
  }
  INFO("largest motion from the start: " << worst_t << " m, " << worst_r << " deg");
  CHECK(worst_t < 0.02);
  CHECK(worst_r < 0.5);
}

TEST_CASE("VIO end to end: 2 s of black frames are bridged by the IMU (no restart)", "[estimator][vio][sim]") {
  const fs::path& seq = sequence("black");
  const EurocDataset ds = EurocDataset::open(seq);
  const int64_t t0 = ds.stereo_frames().front().t_ns;
  auto black = [&](StereoImages& im) {
    if (im.t_ns > t0 + 8'000'000'000 && im.t_ns < t0 + 10'000'000'000)
      for (GrayImage* g : {&im.cam0, &im.cam1}) std::fill(g->pixels.begin(), g->pixels.end(), std::uint8_t{0});
  };
  // The defaults bridge 100 frames (5 s): the 40 black ones go by on the IMU, tracking picks up the
  // old landmarks after them, and every frame has a pose.
  const Run bridged = run(seq, deterministic(), {}, false, {}, black);
  INFO("bridged: ATE " << bridged.ate_m << ", " << bridged.est.size() << " poses");
  CHECK(has(bridged, "bridging by the IMU"));
  CHECK(bridged.restarts == 0);
  CHECK(bridged.ate_m < 0.015);  // measured 6.1 mm (the restart below: 20.4 mm, 39 poses fewer)
  REQUIRE(bridged.est.size() > 300);
  for (std::size_t k = 1; k < bridged.est.size(); ++k) REQUIRE(bridged.est[k].t_ns - bridged.est[k - 1].t_ns < 60'000'000);  // 20 Hz, none missing
  // Until 2026-12-23 the estimator restarted after 20 bridged frames (1 s), and lost poses.
  EstimatorOptions o = deterministic();
  o.tracking.lost_frames_to_reset = 20;
  const Run restarted = run(seq, o, {}, false, {}, black);
  INFO("restarted: ATE " << restarted.ate_m << ", " << restarted.est.size() << " poses");
  CHECK(restarted.restarts == 1);
  CHECK(restarted.est.size() + 20 < bridged.est.size());
}

TEST_CASE("VIO end to end: a window beyond the divergence bounds restarts the estimator", "[estimator][vio][sim]") {
  // This stretch of MH_04 starts at 0.25-0.6 m/s (the first 2 s, where it initializes) and flies at
  // 0.8-1.6 m/s later (the simulator's truth): with a bound of 0.8 m/s the first window passes and a
  // later one diverges. The default (10) never fires (the tests above run without a restart).
  EstimatorOptions o = deterministic();
  o.mapping.divergence_speed_m_s = 0.8;
  const Run r = run(sequence("divergence"), o);
  INFO("speed bound: " << r.restarts << " restarts, " << r.est.size() << " poses");
  REQUIRE(r.initialized_at);
  CHECK(has(r, "restart: window BA diverged: speed"));
  CHECK(r.restarts >= 1);
  for (const auto& p : r.est)
    for (int k = 0; k < 3; ++k) REQUIRE(std::isfinite(p.T_w_b.translation()[k]));
  // A bound on the accelerometer bias below any estimate (the truth: 0.05 m/s^2): the first window
  // itself diverges, so the estimator never starts (and never publishes a pose).
  EstimatorOptions ob = deterministic();
  ob.mapping.divergence_accel_bias_m_s2 = 1e-4;
  const Run b = run(sequence("divergence"), ob);
  CHECK(has(b, "window BA diverged: accelerometer bias"));
  CHECK(has(b, "initialization rejected"));
  CHECK_FALSE(b.initialized_at);
  CHECK(b.est.empty());
}

TEST_CASE("VIO end to end: keyframes while tracking is lost need tracking.lost_keyframe_min_stereo stereo matches", "[estimator][vio][sim]") {
  // 1 s of black frames (every track ends), then 1 s in which both cameras see only a square in the
  // middle of the image: new tracks, few stereo matches, tracking finds no landmark of the window.
  const fs::path& seq = sequence("masked");
  const EurocDataset ds = EurocDataset::open(seq);
  const int64_t t0 = ds.stereo_frames().front().t_ns;
  const int64_t a = t0 + 8'000'000'000, b = t0 + 9'000'000'000, c = t0 + 10'000'000'000;
  constexpr int kHalf = 50;
  auto edit = [&](StereoImages& im) {
    if (im.t_ns <= a || im.t_ns >= c) return;
    for (GrayImage* g : {&im.cam0, &im.cam1})
      for (int y = 0; y < g->height; ++y)
        for (int x = 0; x < g->width; ++x)
          if (im.t_ns < b || std::abs(x - g->width / 2) > kHalf || std::abs(y - g->height / 2) > kHalf)
            g->pixels[static_cast<std::size_t>(y) * static_cast<std::size_t>(g->width) + static_cast<std::size_t>(x)] = 0;
  };
  auto lost_keyframes = [&](const Run& r) {
    int n = 0;
    for (const auto& [t, why] : r.keyframe_reasons) n += why == "lost" && t >= b && t < c;
    return n;
  };
  const Run r8 = run(seq, deterministic(), {}, false, {}, edit);
  EstimatorOptions o = deterministic();
  o.tracking.lost_keyframe_min_stereo = 20;
  const Run r20 = run(seq, o, {}, false, {}, edit);
  INFO("lost keyframes in the masked second: " << lost_keyframes(r8) << " (8 stereo matches), " << lost_keyframes(r20) << " (20); ATE "
       << r8.ate_m << " / " << r20.ate_m << ", restarts " << r8.restarts << " / " << r20.restarts);
  // Measured: 4 keyframes from the square's stereo matches with the default 8, none with 20 (the
  // first "lost" keyframe then comes with the whole images again); ATE 5.8 and 6.0 mm.
  CHECK(lost_keyframes(r8) >= 1);
  CHECK(lost_keyframes(r20) == 0);
  CHECK(r8.restarts == 0);
  CHECK(r8.ate_m < 0.015);
}
