// The estimator's parts against independent computation and the simulator's truth: IMU buffer,
// visual-inertial alignment (exact poses and IMU), static start, moving start on rendered frames,
// stereo and multi-view triangulation and PnP on the frontend's features, the keyframe policy, and the
// window's marginalization against the dense Schur complement of the full problem.
#include <Eigen/Dense>
#include <cmath>
#include <filesystem>
#include <limits>
#include <map>
#include <random>
#include <shared_mutex>

#include "common/numeric.hpp"
#include "sim/simulation.hpp"
#include "sulvio/core/geometry.hpp"
#include "sulvio/core/time.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/estimator/imu_buffer.hpp"
#include "sulvio/estimator/initializer.hpp"
#include "sulvio/estimator/keyframe_policy.hpp"
#include "sulvio/estimator/tracker.hpp"
#include "sulvio/estimator/window.hpp"
#include "sulvio/learning/registry.hpp"
#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/factors/priors.hpp"
#include "sulvio/factors/reprojection.hpp"
#include "sulvio/frontend/stereo_frontend.hpp"

using namespace sulvio;
using namespace sulvio::estimator;
namespace fs = std::filesystem;

namespace {

const fs::path kData = SULVIO_DATA_DIR;

sim::Simulation simulation(double start_s, double seconds, const char* preset = "medium") {
  std::vector<std::size_t> lines;
  const fs::path gt = kData / "euroc" / "V1_01_easy" / "groundtruth_official.txt";
  sim::SimulationOptions o;
  o.start_s = start_s;
  o.seconds = seconds;
  o.seed = 5;
  o.preset = sim::preset(preset);
  return sim::Simulation::create(read_trajectory(gt, &lines), gt, lines, kData / "euroc" / "calibration", o);
}

ImuNoise noise_of(const sim::Simulation& s) { return s.imu_calibration().noise; }

std::shared_ptr<learning::Rig> rig_of(const sim::Simulation& s) {
  auto r = std::make_shared<learning::Rig>();
  for (int c = 0; c < 2; ++c) r->camera[c] = s.camera(c).model, r->T_b_c[c] = s.camera(c).T_b_c;
  return r;
}

/// The stereo rig of EuRoC's calibration.
std::shared_ptr<learning::Rig> euroc_rig() {
  auto rig = std::make_shared<learning::Rig>();
  for (int c = 0; c < 2; ++c) {
    const std::string name = c == 0 ? "cam0" : "cam1";
    const CameraCalibration cal = load_euroc_camera(kData / "euroc" / "calibration" / "mav0" / name / "sensor.yaml", name);
    rig->camera[c] = cal.model, rig->T_b_c[c] = cal.T_b_c;
  }
  return rig;
}

double angle_deg(const Vec3& a, const Vec3& b) { return std::atan2(a.cross(b).norm(), a.dot(b)) * 180.0 / M_PI; }

}  // namespace

TEST_CASE("IMU buffer: coverage, gaps, and integration equal to the factors' own preintegration", "[estimator][imu]") {
  ImuBuffer b;
  std::vector<ImuSample> all;
  for (int k = 0; k < 100; ++k) {
    ImuSample s;
    s.t_ns = 1'000'000'000 + k * 5'000'000 + (k >= 60 ? 40'000'000 : 0);  // a 45 ms gap after sample 59
    s.gyro_rad_s = Vec3(0.1 * std::sin(0.1 * k), 0.2, -0.05 * k / 100.0);
    s.accel_m_s2 = Vec3(0.3, 9.81 + 0.01 * k, -0.2 * std::cos(0.05 * k));
    CHECK(b.add(s));
    all.push_back(s);
  }
  CHECK_FALSE(b.add(all[50]));  // out of order: refused
  const int64_t t0 = 1'002'500'000, t1 = 1'400'000'000;
  CHECK(b.covers(t0, t1));
  CHECK_FALSE(b.covers(999'000'000, t1));
  CHECK(b.longest_gap_s(t0, t1) == Approx(0.045));
  CHECK(b.longest_gap_s(t0, 1'200'000'000) == Approx(0.005));
  ImuPreintegration mine(Vec3::Zero(), Vec3::Zero(), ImuNoise{1e-3, 1e-2, 1e-5, 1e-4});
  b.integrate(t0, t1, &mine);
  const auto ref = ImuPreintegration::integrate_window(b.covering(t0, t1), t0, t1, Vec3::Zero(), Vec3::Zero(), ImuNoise{1e-3, 1e-2, 1e-5, 1e-4});
  CHECK(mine.dt_s() == Approx(ref.dt_s()));
  CHECK((mine.delta_p() - ref.delta_p()).norm() < 1e-12);
  CHECK(mine.delta_R().minus(ref.delta_R()).norm() < 1e-12);
  CHECK((mine.covariance() - ref.covariance()).norm() < 1e-15);
}

TEST_CASE("Visual-inertial alignment recovers gravity, velocities and gyro bias from exact poses", "[estimator][init]") {
  // The simulator's exact states and its noise-free IMU (constant true biases), over 1 s of moving
  // V1_01; the poses expressed in an arbitrary "VO" frame (rotated and shifted).
  const sim::Simulation s = simulation(12.0, 2.0);
  const sim::SynthesizedImu imu = s.imu(/*add_noise=*/false);
  const SE3 T_vo_w = SE3::exp((Vec6() << 0.3, -1.0, 2.0, 0.4, -0.2, 1.1).finished());
  for (bool with_accel_bias : {false, true}) {
    CAPTURE(with_accel_bias);
    ImuBuffer b;
    const Vec3 ba = imu.truth.front().b_a;
    for (const ImuSample& x : imu.samples) {
      ImuSample y = x;
      if (!with_accel_bias) y.accel_m_s2 -= ba;
      b.add(y);
    }
    std::vector<int64_t> t;
    std::vector<SE3> T;
    std::vector<Vec3> v_true;
    for (int k = 0; k <= 10; ++k) {
      const std::size_t i = static_cast<std::size_t>(40 + 20 * k);  // every 0.1 s from 0.2 s on
      t.push_back(imu.truth[i].t_ns);
      T.push_back(T_vo_w * imu.truth[i].T_w_b);
      v_true.push_back(T_vo_w.so3() * imu.truth[i].v_w);
    }
    const AlignmentResult r = align_visual_inertial(t, T, b, noise_of(s), InitOptions{}, 9.81);
    INFO(r.why);
    REQUIRE(r.ok);
    const Vec3 g_true = T_vo_w.so3() * Vec3(0, 0, -9.81);
    CHECK((r.b_g - imu.truth.front().b_g).norm() < 2e-4);
    // An accelerometer bias is not estimated: it tilts gravity by about |b_a| / g.
    const double tilt_bound = with_accel_bias ? 1.2 * ba.norm() / 9.81 * 180 / M_PI + 0.02 : 0.02;
    CHECK(angle_deg(r.g_vo, g_true) < tilt_bound);
    double worst_v = 0.0;
    for (std::size_t k = 0; k < v_true.size(); ++k) worst_v = std::max(worst_v, (r.v_vo[k] - v_true[k]).norm());
    CHECK(worst_v < (with_accel_bias ? 0.05 : 0.005));
  }
  // An IMU that does not fit the poses (accelerometer 20% weak: |g| 7.85) is refused.
  ImuBuffer b;
  for (const ImuSample& x : imu.samples) {
    ImuSample y = x;
    y.accel_m_s2 *= 0.8;
    b.add(y);
  }
  std::vector<int64_t> t;
  std::vector<SE3> T;
  for (int k = 0; k <= 10; ++k) {
    const std::size_t i = static_cast<std::size_t>(40 + 20 * k);
    t.push_back(imu.truth[i].t_ns);
    T.push_back(imu.truth[i].T_w_b);
  }
  const AlignmentResult bad = align_visual_inertial(t, T, b, noise_of(s), InitOptions{}, 9.81);
  CHECK_FALSE(bad.ok);
  CHECK(bad.gravity_norm == Approx(0.8 * 9.81).epsilon(0.02));
  CHECK(bad.why.find("|g|") != std::string::npos);
}

TEST_CASE("Static start: gravity direction, gyro bias and the accelerometer bias along gravity from rest", "[estimator][init]") {
  // A body at rest, tilted, with IMU white noise at EuRoC's densities and known biases; the images
  // show the same features every frame.
  const SO3 R_w_b = SO3::exp(Vec3(0.3, -0.2, 1.0));
  const Vec3 bg(0.01, -0.02, 0.005), ba(0.03, -0.04, 0.05);
  std::mt19937 g(3);
  std::normal_distribution<double> n(0.0, 1.0);
  ImuBuffer imu;
  const double sg = 1.7e-4 * std::sqrt(200.0), sa = 2e-3 * std::sqrt(200.0);
  for (int k = 0; k <= 600; ++k) {
    ImuSample s;
    s.t_ns = k * 5'000'000LL;
    s.gyro_rad_s = bg + sg * Vec3(n(g), n(g), n(g));
    s.accel_m_s2 = R_w_b.inverse() * Vec3(0, 0, 9.81) + ba + sa * Vec3(n(g), n(g), n(g));
    imu.add(s);
  }
  std::vector<FeatureObservation> features;
  for (int i = 0; i < 60; ++i) {
    FeatureObservation f;
    f.id = static_cast<std::uint64_t>(i);
    f.px0 = Vec2(10.0 * i, 5.0 * i);
    f.stereo = true;
    features.push_back(f);
  }
  EstimatorOptions o;
  const auto rig = euroc_rig();
  Initializer init(o, rig, ImuNoise{1.7e-4, 2e-3, 2e-5, 3e-3});
  Initializer::Result r;
  int frames = 0;
  for (int64_t t = 0; t <= 2'000'000'000 && !r.ready; t += 50'000'000, ++frames) r = init.add_frame(t, features, imu);
  REQUIRE(r.ready);
  CHECK(r.at_rest);
  CHECK(frames == 21);  // ready as soon as the rest window (1 s) is full
  INFO(r.message);
  const NavState& x = r.keyframes.front().state;
  const Vec3 up_est = x.T_w_b.so3().inverse() * Vec3::UnitZ(), up_true = R_w_b.inverse() * Vec3::UnitZ();
  // Tilt: the horizontal accelerometer bias looks like a tilt (0.05 / 9.81 rad = 0.29 deg here).
  CHECK(angle_deg(up_est, up_true) < 0.35);
  CHECK((x.b_g - bg).norm() < 1e-3);
  CHECK(x.b_a.dot(up_est) == Approx(ba.dot(up_true)).margin(0.01));
  CHECK(x.v_w.norm() == 0.0);
  // A moving IMU (one strong jolt) is not at rest.
  ImuBuffer moving;
  for (int k = 0; k <= 600; ++k) {
    ImuSample s;
    s.t_ns = k * 5'000'000LL;
    s.gyro_rad_s = bg + Vec3(0, 0, k % 40 < 20 ? 0.5 : -0.5);
    s.accel_m_s2 = R_w_b.inverse() * Vec3(0, 0, 9.81) + Vec3(k % 50 < 25 ? 3.0 : -3.0, 0, 0);
    moving.add(s);
  }
  Initializer init2(o, rig, ImuNoise{1.7e-4, 2e-3, 2e-5, 3e-3});
  Initializer::Result r2;
  for (int64_t t = 0; t <= 1'500'000'000; t += 50'000'000) r2 = init2.add_frame(t, features, moving);
  CHECK_FALSE(r2.at_rest);
}

TEST_CASE("Moving start on rendered frames: the alignment matches the simulator's truth", "[estimator][init][sim]") {
  // Four starts of V1_01 in flight (one, 12 s, before the detector's edge test). A start's tilt moves
  // with a few of its 200 detections: the edge test (FrontendOptions::min_corner_ratio) changed
  // frames 7-20 of the 12 s start by 1-7 features and its worst tilt from 0.665 to 1.022 deg, the 8 s
  // start's from 0.59 to 0.79; 16 and 20 s within 0.01. Measured over 8 starts (8-30 s, scratch): 0.56-0.67
  // deg without the test, 0.56-1.02 with it, means 0.613 and 0.682; over these four 0.63 and 0.77.
  double sum_tilt = 0;
  for (const double start_s : {8.0, 12.0, 16.0, 20.0}) {
    INFO("start at " << start_s << " s");
    const sim::Simulation s = simulation(start_s, 2.6);
    const sim::SynthesizedImu imu = s.imu();
    ImuBuffer b;
    for (const ImuSample& x : imu.samples) b.add(x);
    EstimatorOptions o;
    StereoFrontend fe(s.camera(0), s.camera(1), o.frontend);
    Initializer init(o, rig_of(s), noise_of(s));
    Initializer::Result r;
    std::size_t f = 0;
    for (; f < s.frame_times().size() && !r.ready; ++f) {
      const int64_t t = s.frame_times()[f];
      std::optional<Mat3> R;
      if (f > 0) R = (s.T_w_c(0, s.frame_times()[f - 1]).so3().inverse() * s.T_w_c(0, t).so3()).matrix();
      const FrameRecord rec = fe.process(t, s.render(0, f), s.render(1, f), R);
      r = init.add_frame(t, rec.features, b);
    }
    INFO(r.message);
    REQUIRE(r.ready);
    CHECK_FALSE(r.at_rest);
    CHECK(f <= 30);  // the alignment window is 1 s: ready within 1.5 s
    const auto truth_at = [&](int64_t t) {
      for (const auto& g : imu.truth)
        if (g.t_ns == t) return g;
      FAIL("no truth at the keyframe stamp");
      return imu.truth.front();
    };
    // Gravity direction in the body frame and speed, which do not depend on the world's yaw and origin.
    double worst_tilt = 0, worst_v = 0;
    for (const auto& k : r.keyframes) {
      const GroundTruthState g = truth_at(k.state.t_ns);
      worst_tilt = std::max(worst_tilt, angle_deg(k.state.T_w_b.so3().inverse() * Vec3::UnitZ(), g.T_w_b.so3().inverse() * Vec3::UnitZ()));
      worst_v = std::max(worst_v, std::abs(k.state.v_w.norm() - g.v_w.norm()));
    }
    CHECK(worst_tilt < 1.25);
    CHECK(worst_v < 0.05);
    CHECK((r.keyframes.back().state.b_g - imu.truth.front().b_g).norm() < 0.005);
    sum_tilt += worst_tilt;
  }
  CHECK(sum_tilt / 4.0 < 0.9);
}

TEST_CASE("Triangulation and PnP on the frontend's features against the simulator's truth", "[estimator][geometry][sim]") {
  const sim::Simulation s = simulation(20.0, 1.2, "easy");
  StereoFrontend fe(s.camera(0), s.camera(1), FrontendOptions{});
  std::vector<FrameRecord> recs;
  for (std::size_t f = 0; f < 21; ++f) {
    const int64_t t = s.frame_times()[f];
    std::optional<Mat3> R;
    if (f > 0) R = (s.T_w_c(0, s.frame_times()[f - 1]).so3().inverse() * s.T_w_c(0, t).so3()).matrix();
    recs.push_back(fe.process(t, s.render(0, f), s.render(1, f), R));
  }
  const auto bearing = [](const Vec2& xy) { return Vec3(xy.x(), xy.y(), 1.0).normalized(); };
  // Stereo, frame 0: relative depth error against the true scene point under the feature.
  const int64_t t0 = recs[0].t_ns;
  std::vector<double> rel;
  std::vector<Vec3> pw;
  std::vector<Vec3> bc;
  for (const auto& f : recs[0].features) {
    if (!f.stereo) continue;
    const auto X = s.feature_point(0, t0, f.px0);
    if (!X) continue;
    Vec3 p;
    TriangulationInfo info;
    if (!triangulate({s.T_w_c(0, t0), s.T_w_c(1, t0)}, {bearing(f.xy0), bearing(f.xy1)}, &p, &info)) continue;
    // The error in units of disparity: a disparity error d moves the point by z^2 d / (f b), so
    // |p - X| f b / z^2 is the disparity error in pixels (baseline b 0.11 m, focal f 458 px).
    const double depth = (s.T_w_c(0, t0).inverse() * *X).z();
    rel.push_back((p - *X).norm() * 458.0 * 0.110 / (depth * depth));
  }
  REQUIRE(rel.size() > 100);
  std::sort(rel.begin(), rel.end());
  INFO("disparity-equivalent error: median " << rel[rel.size() / 2] << " px, 90% " << rel[rel.size() * 9 / 10] << " px");
  // The frontend's stereo error against the truth: 0.094 px median on sim easy, 2.5% beyond 2 px
  // (docs/frontend.md).
  CHECK(rel[rel.size() / 2] < 0.2);
  CHECK(rel[rel.size() * 9 / 10] < 1.5);
  // With the true projections (through the real distortion) instead of the tracked pixels, the
  // triangulation is exact.
  double worst_exact = 0.0;
  int exact_n = 0;
  for (const auto& f : recs[0].features) {
    const auto X = s.feature_point(0, t0, f.px0);
    if (!X) continue;
    const auto u0 = s.project(0, t0, *X, false), u1 = s.project(1, t0, *X, false);
    Vec3 b0, b1, p;
    if (!u0 || !u1 || !s.camera(0).model->unproject(*u0, &b0) || !s.camera(1).model->unproject(*u1, &b1)) continue;
    REQUIRE(triangulate({s.T_w_c(0, t0), s.T_w_c(1, t0)}, {b0, b1}, &p));
    worst_exact = std::max(worst_exact, (p - *X).norm() / (s.T_w_c(0, t0).inverse() * *X).z());
    ++exact_n;
  }
  CHECK(exact_n > 100);
  CHECK(worst_exact < 1e-6);
  // Multi-view: tracks seen at frames 0 and 20 (1 s apart), cam0 only.
  const int64_t t1 = recs[20].t_ns;
  std::vector<double> mv;
  for (const auto& f1 : recs[20].features) {
    for (const auto& f0 : recs[0].features) {
      if (f0.id != f1.id) continue;
      const auto X = s.feature_point(0, t0, f0.px0);
      Vec3 p;
      TriangulationInfo info;
      if (!X || !triangulate({s.T_w_c(0, t0), s.T_w_c(0, t1)}, {bearing(f0.xy0), bearing(f1.xy0)}, &p, &info)) continue;
      if (info.parallax_rad < 2.0 * M_PI / 180.0) continue;
      mv.push_back((p - *X).norm() / (s.T_w_c(0, t0).inverse() * *X).z());
      pw.push_back(*X);
      bc.push_back(bearing(f1.xy0));
    }
  }
  REQUIRE(mv.size() > 30);
  std::sort(mv.begin(), mv.end());
  CHECK(mv[mv.size() / 2] < 0.02);
  // PnP at frame 20 from the true points of the tracked features: the true camera pose.
  PnpOptions po;
  po.threshold_rad = 2.0 / 458.0;
  PnpResult res;
  REQUIRE(pnp_ransac(pw, bc, po, &res));
  const SE3 err = res.T_c_w * s.T_w_c(0, t1);
  CHECK(err.translation().norm() < 0.01);
  CHECK(err.so3().log().norm() * 180 / M_PI < 0.1);
}

TEST_CASE("Keyframe policy: time, parallax and tracking", "[estimator][keyframe]") {
  const KeyframeOptions o;
  CHECK_FALSE(decide_keyframe(o, 0.05, 100.0, 10, 200).make);  // too soon, whatever else
  CHECK(std::string(decide_keyframe(o, 0.6, 3.0, 200, 200).reason) == "time");
  // A still camera gets no keyframe for time alone until still_max_interval_s; an unknown parallax
  // (NaN) is not still; still_parallax_px 0 switches the rule off.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  CHECK_FALSE(decide_keyframe(o, 0.6, 0.3, 200, 200).make);
  CHECK(std::string(decide_keyframe(o, 0.6, o.still_parallax_px, 200, 200).reason) == "time");  // the threshold itself is not still
  CHECK_FALSE(decide_keyframe(o, 4.9, 0.3, 200, 200).make);
  CHECK(std::string(decide_keyframe(o, 5.0, 0.3, 200, 200).reason) == "time");
  CHECK(std::string(decide_keyframe(o, 0.6, nan, 200, 200).reason) == "time");
  CHECK(std::string(decide_keyframe(o, 0.6, 0.3, 30, 200).reason) == "few-tracked");  // still, but the map thins out
  KeyframeOptions off = o;
  off.still_parallax_px = 0.0;
  CHECK(std::string(decide_keyframe(off, 0.6, 0.0, 200, 200).reason) == "time");
  CHECK(std::string(decide_keyframe(o, 0.2, 20.0, 200, 200).reason) == "parallax");
  CHECK(std::string(decide_keyframe(o, 0.2, 2.0, 30, 200).reason) == "few-tracked");
  CHECK(std::string(decide_keyframe(o, 0.2, 2.0, 100, 200).reason) == "tracked-ratio");
  CHECK_FALSE(decide_keyframe(o, 0.2, 2.0, 150, 200).make);
  // Parallax: a pure rotation moves every feature yet gives none; a translation does.
  std::vector<FeatureObservation> kf, now_rot, now_trans;
  const Mat3 R = SO3::exp(Vec3(0.0, 0.05, 0.01)).matrix();
  for (int i = 0; i < 40; ++i) {
    FeatureObservation f;
    f.id = static_cast<std::uint64_t>(i);
    const Vec3 p(0.1 * (i % 7) - 0.3, 0.08 * (i % 5) - 0.2, 2.0 + 0.1 * i);
    f.xy0 = p.head<2>() / p.z();
    kf.push_back(f);
    const Vec3 pr = R * p;
    f.xy0 = pr.head<2>() / pr.z();
    now_rot.push_back(f);
    const Vec3 pt = p + Vec3(0.2, 0.0, 0.0);
    f.xy0 = pt.head<2>() / pt.z();
    now_trans.push_back(f);
  }
  CHECK(median_parallax_px(kf, now_rot, R, 458.0) < 1e-9);
  CHECK(median_parallax_px(kf, now_trans, Mat3::Identity(), 458.0) > 10.0);
  CHECK(std::isnan(median_parallax_px(kf, {}, Mat3::Identity(), 458.0)));
}

TEST_CASE("Window marginalization equals the dense Schur complement of the full problem", "[estimator][marginalization]") {
  // Three keyframes (pose, velocity, biases) with IMU and bias-walk factors, a prior on the first,
  // and landmarks observed by all of them; marginalize keyframe 0 and the landmarks seen only up to
  // keyframe 1. Reference: the dense J'J of all the folded factors, Schur-complemented.
  const sim::Simulation s = simulation(15.0, 1.5);
  const sim::SynthesizedImu imu = s.imu();
  const ImuNoise noise = noise_of(s);
  solver::Values values;
  solver::Problem problem;
  std::vector<solver::FactorId> fold;
  std::vector<solver::VarId> pose, vel, bias, lms;
  std::mt19937 g(9);
  std::normal_distribution<double> n(0.0, 1.0);
  const std::size_t idx[3] = {0, 60, 120};
  for (std::size_t k = 0; k < 3; ++k) {
    const GroundTruthState& x = imu.truth[idx[k]];
    pose.push_back(values.add_se3(x.T_w_b.plus(0.01 * Vec6(n(g), n(g), n(g), n(g), n(g), n(g)))));
    vel.push_back(values.add_vector(Vec3(x.v_w + 0.02 * Vec3(n(g), n(g), n(g)))));
    bias.push_back(values.add_vector(Vec6::Zero()));
  }
  fold.push_back(problem.add_factor(std::make_shared<Se3PriorFactor>(imu.truth[0].T_w_b), {pose[0]}, Eigen::MatrixXd(100.0 * Eigen::MatrixXd::Identity(6, 6))));
  fold.push_back(problem.add_factor(std::make_shared<VectorPriorFactor<6>>(Vec6::Zero()), {bias[0]}, Eigen::MatrixXd(10.0 * Eigen::MatrixXd::Identity(6, 6))));
  std::vector<solver::FactorId> kept_factors;
  for (std::size_t k = 0; k + 1 < 3; ++k) {
    auto pre = std::make_shared<ImuPreintegration>(ImuPreintegration::integrate_window(imu.samples, imu.truth[idx[k]].t_ns, imu.truth[idx[k + 1]].t_ns,
                                                                                       Vec3::Zero(), Vec3::Zero(), noise));
    const solver::FactorId a = problem.add_factor(std::make_shared<ImuFactor>(pre), {pose[k], vel[k], bias[k], pose[k + 1], vel[k + 1]},
                                                  sqrt_information(pre->covariance()));
    const solver::FactorId w = problem.add_factor(std::make_shared<BiasRandomWalkFactor>(), {bias[k], bias[k + 1]},
                                                  sqrt_information(BiasRandomWalkFactor::covariance(noise, pre->dt_s())));
    (k == 0 ? fold : kept_factors).push_back(a);
    (k == 0 ? fold : kept_factors).push_back(w);
  }
  const auto huber = std::make_shared<solver::HuberLoss>(1.5);
  for (int l = 0; l < 25; ++l) {
    const Vec3 X = imu.truth[60].T_w_b * s.camera(0).T_b_c * Vec3(0.6 * n(g), 0.4 * n(g), 3.0 + std::abs(n(g)));
    const solver::VarId v = values.add_vector(Vec3(X + 0.05 * Vec3(n(g), n(g), n(g))));
    problem.set_eliminate(v);
    const bool marginalized = l < 15;  // seen by keyframes 0 and 1 only
    if (marginalized) lms.push_back(v);
    for (std::size_t k = 0; k < (marginalized ? 2u : 3u); ++k) {
      const SE3 Twc = imu.truth[idx[k]].T_w_b * s.camera(0).T_b_c;
      Vec2 uv;
      REQUIRE(s.camera(0).model->project(Twc.inverse() * X, &uv));
      const solver::FactorId f = problem.add_factor(std::make_shared<ReprojectionFactor>(s.camera(0).model, s.camera(0).T_b_c, uv + Vec2(n(g), n(g))),
                                                    {pose[k], v}, Eigen::MatrixXd(Eigen::Matrix2d::Identity() / 0.8), huber);
      if (marginalized) fold.push_back(f);
    }
  }
  std::vector<solver::VarId> kept;
  const auto prior = marginalize_factors(problem, values, fold, {pose[0], vel[0], bias[0]}, lms, &kept);
  REQUIRE(prior);
  // Kept: keyframe 1's pose, velocity and biases (keyframe 2 takes no part in the folded factors).
  CHECK(kept == std::vector<solver::VarId>({pose[1], vel[1], bias[1]}));
  // Dense reference over [kf0 (15); lms (45); kf1 (15)], robust weights at the current residuals.
  std::vector<solver::VarId> order = {pose[0], vel[0], bias[0]};
  order.insert(order.end(), lms.begin(), lms.end());
  order.insert(order.end(), {pose[1], vel[1], bias[1]});
  std::map<solver::VarId, int> col;
  int ncols = 0;
  for (solver::VarId v : order) col[v] = ncols, ncols += values.tangent_dim(v);
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(ncols, ncols);
  Eigen::VectorXd bvec = Eigen::VectorXd::Zero(ncols);
  for (solver::FactorId f : fold) {
    const solver::FactorEntry& e = problem.factor(f);
    const int rd = e.factor->residual_dim();
    std::vector<const double*> params;
    std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jac;
    std::vector<double*> jp;
    for (solver::VarId v : e.vars) params.push_back(values.data(v)), jac.emplace_back(rd, values.tangent_dim(v));
    for (auto& j : jac) jp.push_back(j.data());
    Eigen::VectorXd r(rd);
    REQUIRE(e.factor->evaluate(params.data(), r.data(), jp.data()));
    Eigen::MatrixXd J = Eigen::MatrixXd::Zero(rd, ncols);
    for (std::size_t k = 0; k < e.vars.size(); ++k) J.middleCols(col[e.vars[k]], jac[k].cols()) = jac[k];
    const Eigen::MatrixXd L = e.sqrt_info.size() ? e.sqrt_info : Eigen::MatrixXd::Identity(rd, rd);
    J = L * J;
    r = L * r;
    double w = 1.0;
    if (e.loss) {
      double rho[3];
      e.loss->evaluate(r.squaredNorm(), rho);
      w = rho[1];  // IRLS weight (the solver's Triggs correction reduces to it for Huber)
    }
    H += w * J.transpose() * J;
    bvec += w * J.transpose() * r;
  }
  const int nm = 60, nk = 15;
  const Eigen::MatrixXd Hs = H.bottomRightCorner(nk, nk) - H.bottomLeftCorner(nk, nm) * H.topLeftCorner(nm, nm).inverse() * H.topRightCorner(nm, nk);
  const Eigen::VectorXd bs = bvec.tail(nk) - H.bottomLeftCorner(nk, nm) * H.topLeftCorner(nm, nm).inverse() * bvec.head(nm);
  CHECK_MATRIX_CLOSE(prior->information(), Hs, 1e-7);
  CHECK_MATRIX_CLOSE(prior->information_vector(), bs, 1e-7);
}

TEST_CASE("Tracking reference: a lagging map's correction is applied once, and its covariance carried to the reference", "[estimator][tracking]") {
  const auto rig = euroc_rig();
  std::shared_mutex m;
  std::map<std::string, std::string> eff;
  auto learner = learning::make_learner("uniform", {}, &eff);
  Tracker tr(EstimatorOptions{}, rig, ImuNoise{1.7e-4, 2e-3, 2e-5, 3e-3}, learner.get(), &m);
  auto state = [](int64_t t, const Vec3& p) {
    NavState x;
    x.t_ns = t;
    x.T_w_b = SE3(SO3::exp(Vec3(0.0, 0.0, 0.1 * p.x())), p);
    return x;
  };
  tr.set_reference(1, state(0, Vec3(0, 0, 0)), Mat15::Identity());
  tr.rebase(2, state(1, Vec3(1, 0, 0)));  // keyframe 2 sent while keyframe 1 is still being mapped
  // The map for keyframe 1 arrives: the BA moved it by C.
  const SE3 C(SO3::exp(Vec3(0.0, 0.0, 0.02)), Vec3(0.05, -0.03, 0.01));
  auto map1 = std::make_shared<MapSnapshot>();
  map1->keyframe_seq = 1;
  map1->newest = state(0, Vec3(0, 0, 0));
  map1->newest.T_w_b = C * map1->newest.T_w_b;
  // The BA's covariance of keyframe 1, carried to the reference (keyframe 2's pose, T_ref = T_kf D):
  // against the numeric Jacobian of d -> Log(T_ref^-1 T_kf Exp(d) D).
  Mat15 S = Mat15::Zero();
  {
    std::mt19937 rng(3);
    std::normal_distribution<double> n;
    Eigen::Matrix<double, 15, 15> L;
    for (int i = 0; i < 15 * 15; ++i) L.data()[i] = n(rng);
    S = L * L.transpose() * 1e-4 + Mat15::Identity() * 1e-6;
  }
  tr.set_map(map1, S);
  const SE3 expected = C * state(1, Vec3(1, 0, 0)).T_w_b;
  CHECK(tr.reference().T_w_b.minus(expected).norm() < 1e-12);
  {
    const SE3 T_kf = map1->newest.T_w_b, D = T_kf.inverse() * expected;
    Eigen::Matrix<double, 6, 6> J;
    for (int k = 0; k < 6; ++k) {
      Vec6 d = Vec6::Zero();
      d(k) = 1e-6;
      J.col(k) = ((T_kf * SE3::exp(d) * D).minus(expected) - (T_kf * SE3::exp(-d) * D).minus(expected)) / 2e-6;
    }
    const Eigen::Matrix<double, 6, 6> want = J * S.topLeftCorner<6, 6>() * J.transpose();
    CHECK((tr.reference_covariance().topLeftCorner<6, 6>() - want).norm() < 1e-8 * want.norm());
    CHECK((tr.reference_covariance().topRightCorner<6, 9>() - J * S.topRightCorner<6, 9>()).norm() < 1e-8 * S.norm());
    CHECK((tr.reference_covariance().bottomRightCorner<9, 9>() - S.bottomRightCorner<9, 9>()).norm() < 1e-12);
  }
  tr.rebase(3, state(2, Vec3(2, 0, 0)));  // keyframe 3, tracked in the corrected frame
  // The map for keyframe 2 arrives, consistent with the correction: the reference must not move again.
  auto map2 = std::make_shared<MapSnapshot>();
  map2->keyframe_seq = 2;
  map2->newest = state(1, Vec3(1, 0, 0));
  map2->newest.T_w_b = expected;
  tr.set_map(map2, Mat15::Identity());
  CHECK(tr.reference().T_w_b.minus(state(2, Vec3(2, 0, 0)).T_w_b).norm() < 1e-12);
}

TEST_CASE("Tracking moves its reference to the last tracked frame: 5 s without a keyframe, under an accelerometer error", "[estimator][tracking]") {
  // Noise-free stereo features of 1500 landmarks around a body that moves and turns; the IMU's
  // accelerometer reads 0.1 m/s^2 more along body x than the reference's bias says (what a scale
  // factor makes of gravity). No keyframe for 5 s at 20 Hz: a prediction from the keyframe would be
  // 0.5 a t^2 = 1.25 m off at the end (the failure of the still camera in the near room). Tracking
  // moves its reference to the last tracked frame once it is older than reference_horizon_s, and
  // learns the bias error from the poses.
  const auto rig = euroc_rig();
  const Vec3 g(0.0, 0.0, -9.81), w_b(0.1, -0.2, 0.3), ba_error(0.1, 0.0, 0.0);
  const SO3 R0 = SO3::exp(Vec3(0.3, -0.2, 0.5));
  auto pose = [&](double t) { return SE3(R0 * SO3::exp(w_b * t), Vec3(0.4 * std::sin(0.8 * t), 0.3 * std::sin(1.1 * t), 0.1 * std::cos(0.5 * t))); };
  auto velocity = [](double t) { return Vec3(0.32 * std::cos(0.8 * t), 0.33 * std::cos(1.1 * t), -0.05 * std::sin(0.5 * t)); };
  auto acceleration = [](double t) { return Vec3(-0.256 * std::sin(0.8 * t), -0.363 * std::sin(1.1 * t), -0.025 * std::cos(0.5 * t)); };
  const int64_t t0 = 1'000'000'000'000LL;
  auto at = [&](double t) { return t0 + static_cast<int64_t>(std::llround(t * 1e9)); };
  ImuBuffer imu;
  for (int k = 0; k <= 200 * 6; ++k) {
    const double t = k / 200.0;
    ImuSample s;
    s.t_ns = at(t);
    s.gyro_rad_s = w_b;
    s.accel_m_s2 = pose(t).so3().inverse() * (acceleration(t) - g) + ba_error;
    REQUIRE(imu.add(s));
  }
  auto map = std::make_shared<MapSnapshot>();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (std::uint64_t id = 1; map->landmarks.size() < 1500; ++id) {
    const Vec3 d(u(rng), u(rng), u(rng));
    if (d.norm() < 0.2 || d.norm() > 1.0) continue;
    learning::Landmark lm;
    lm.id = id;
    lm.p_w = d.normalized() * (3.0 + 3.0 * (0.5 + 0.5 * u(rng)));
    map->landmarks[id] = lm;
  }
  auto features = [&](double t) {
    std::vector<FeatureObservation> fs;
    for (const auto& [id, lm] : map->landmarks) {
      FeatureObservation f;
      f.id = id;
      bool seen[2] = {false, false};
      for (int c = 0; c < 2; ++c) {
        const Vec3 p_c = (pose(t) * rig->T_b_c[c]).inverse() * lm.p_w;
        Vec2 uv;
        seen[c] = p_c.z() > 0.2 && rig->camera[c]->project(p_c, &uv) && rig->camera[c]->in_image(uv, 2.0);
        (c == 0 ? f.px0 : f.px1) = uv;
        (c == 0 ? f.xy0 : f.xy1) = p_c.head<2>() / p_c.z();
      }
      f.stereo = seen[1];
      if (seen[0]) fs.push_back(f);
    }
    return fs;
  };
  NavState s0;
  s0.t_ns = at(0.0), s0.T_w_b = pose(0.0), s0.v_w = velocity(0.0);
  Mat15 C0 = Mat15::Zero();
  C0.diagonal() << Vec3::Constant(1e-6), Vec3::Constant(1e-6), Vec3::Constant(1e-4), Vec3::Constant(1e-6), Vec3::Constant(1e-2);
  map->keyframe_seq = 1;
  map->newest = s0;
  std::shared_mutex m;
  std::map<std::string, std::string> eff;
  auto learner = learning::make_learner("uniform", {}, &eff);
  for (const double horizon : {0.0, 0.5}) {
    EstimatorOptions o;
    o.tracking.reference_horizon_s = horizon;
    Tracker tr(o, rig, ImuNoise{1.7e-4, 2e-3, 2e-5, 3e-3}, learner.get(), &m);
    tr.set_reference(1, s0, C0);
    tr.set_map(map, C0);
    double worst_prediction = 0.0, worst_pose = 0.0, worst_velocity_late = 0.0, oldest_reference = 0.0;
    int fewest_inliers = 1 << 30;
    for (int k = 1; k <= 100; ++k) {
      const double t = k / 20.0;
      const NavState pred = tr.predict(at(t), imu);
      worst_prediction = std::max(worst_prediction, (pred.T_w_b.translation() - pose(t).translation()).norm());
      oldest_reference = std::max(oldest_reference, dt_s(tr.reference().t_ns, at(t)));
      const std::vector<FeatureObservation> fs = features(t);
      REQUIRE(fs.size() >= 100);
      const TrackingOutput out = tr.track(at(t), fs, imu);
      REQUIRE(out.ok);
      CHECK(!out.relocalized);
      fewest_inliers = std::min(fewest_inliers, static_cast<int>(out.inlier_ids.size()) * 100 / static_cast<int>(fs.size()));
      worst_pose = std::max(worst_pose, out.state.T_w_b.minus(pose(t)).norm());
      if (t >= 1.0) worst_velocity_late = std::max(worst_velocity_late, (out.state.v_w - velocity(t)).norm());
    }
    INFO("horizon " << horizon << " s: prediction " << worst_prediction * 1e3 << " mm, pose " << worst_pose * 1e3 << " mm|mrad, velocity after 1 s "
                    << worst_velocity_late * 1e3 << " mm/s, inliers " << fewest_inliers << "% at least, reference " << oldest_reference
                    << " s old at most, b_a " << tr.reference().b_a.transpose());
    // One frame, or the horizon plus one frame; the prediction over 0.55 s before the error is
    // learned: 0.5 * 0.1 * 0.55^2 = 15 mm.
    CHECK(oldest_reference < horizon + 0.05 + 1e-6);
    CHECK(worst_prediction < (horizon == 0.0 ? 2e-3 : 0.02));
    CHECK(worst_pose < 1e-3);
    CHECK(worst_velocity_late < 0.02);
    CHECK(fewest_inliers == 100);
    CHECK((tr.reference().b_a - ba_error).norm() < 0.03);  // the error learned, as a bias
    CHECK(tr.keyframe_seq() == 1);
  }
}
