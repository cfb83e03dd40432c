// IMU synthesis: noise-free samples are the spline's; noise and bias random walks have the densities'
// statistics; the same seed gives the same samples.
#include <random>

#include "common/numeric.hpp"
#include "sim/imu_synthesis.hpp"
#include "sulvio/factors/imu_consistency.hpp"
#include "sulvio/core/trajectory_io.hpp"

using namespace sulvio;

namespace {
SplineTrajectory motion() {
  Trajectory gt = read_trajectory(std::filesystem::path(SULVIO_DATA_DIR) / "euroc" / "V1_01_easy" / "groundtruth_official.txt");
  gt.resize(20000);  // 100 s
  return SplineTrajectory::fit(gt, 50'000'000);
}
sim::ImuSynthesisOptions options() {
  sim::ImuSynthesisOptions o;
  o.noise = {1.6968e-04, 2.0e-3, 1.9393e-05, 3.0e-3};
  o.initial_bias_gyro = Vec3(0.002, -0.001, 0.003);
  o.initial_bias_accel = Vec3(0.05, -0.08, 0.1);
  return o;
}
}  // namespace

TEST_CASE("IMU synthesis: statistics, biases and determinism", "[tools][sim]") {
  const SplineTrajectory s = motion();
  const int64_t t0 = s.start_ns(), t1 = t0 + 90'000'000'000LL;
  auto o = options();
  o.add_noise = false;
  const auto ideal = sim::synthesize_imu(s, t0, t1, o);
  REQUIRE(ideal.samples.size() == 18001);
  CHECK((ideal.samples[100].gyro_rad_s - s.imu(ideal.samples[100].t_ns, o.gravity_w).gyro_rad_s - o.initial_bias_gyro).norm() < 1e-15);

  o.add_noise = true;
  const auto noisy = sim::synthesize_imu(s, t0, t1, o);
  const double dt = 0.005;
  // White noise: measurement - ideal - true bias.
  double sg = 0.0, sa = 0.0, rg = 0.0, ra = 0.0;
  const std::size_t n = noisy.samples.size();
  for (std::size_t k = 0; k < n; ++k) {
    sg += (noisy.samples[k].gyro_rad_s - ideal.samples[k].gyro_rad_s + o.initial_bias_gyro - noisy.truth[k].b_g).squaredNorm();
    sa += (noisy.samples[k].accel_m_s2 - ideal.samples[k].accel_m_s2 + o.initial_bias_accel - noisy.truth[k].b_a).squaredNorm();
    if (k + 1 < n) {
      rg += (noisy.truth[k + 1].b_g - noisy.truth[k].b_g).squaredNorm();
      ra += (noisy.truth[k + 1].b_a - noisy.truth[k].b_a).squaredNorm();
    }
  }
  const double N = static_cast<double>(n);
  CHECK(std::sqrt(sg / (3 * N)) == Approx(1.6968e-04 / std::sqrt(dt)).epsilon(0.02));
  CHECK(std::sqrt(sa / (3 * N)) == Approx(2.0e-3 / std::sqrt(dt)).epsilon(0.02));
  CHECK(std::sqrt(rg / (3 * (N - 1))) == Approx(1.9393e-05 * std::sqrt(dt)).epsilon(0.02));
  CHECK(std::sqrt(ra / (3 * (N - 1))) == Approx(3.0e-3 * std::sqrt(dt)).epsilon(0.02));
  CHECK(noisy.truth.front().b_g == o.initial_bias_gyro);

  const auto again = sim::synthesize_imu(s, t0, t1, o);
  CHECK(again.samples.back().accel_m_s2 == noisy.samples.back().accel_m_s2);
  o.seed = 2;
  const auto other = sim::synthesize_imu(s, t0, t1, o);
  CHECK(other.samples.back().accel_m_s2 != noisy.samples.back().accel_m_s2);
}

TEST_CASE("IMU factor on the simulator's noisy IMU: whitened residuals at the true states are chi2(9)", "[tools][sim][imu]") {
  // The consistency check with exact truth: residuals over 0.5 s, whitened by the propagated
  // covariance, must have mean chi2 9. First with the bias random walk off (the preintegrated
  // covariance leaves it to the bias factor); then with a walk 10x the EuRoC densities, which the
  // in-interval walk term of the consistency check (factors/imu_consistency.hpp) must account for.
  const SplineTrajectory s = motion();
  const int64_t t0 = s.start_ns(), t1 = t0 + 90'000'000'000LL;
  auto o = options();
  o.seed = 11;
  // 3 standard errors of the mean of chi2(9) over 179 intervals: +-0.95.
  const double tolerance = 0.95;

  o.noise.gyro_random_walk = 0.0;
  o.noise.accel_random_walk = 0.0;
  const auto still = sim::synthesize_imu(s, t0, t1, o);
  const auto a = summarize_imu_chi2(make_imu_check_intervals(still.samples, still.truth, 0.5, o.noise, o.gravity_w), ImuErrorModel{});
  WARN("simulated IMU, no bias walk, " << a.count << " intervals of 0.5 s: mean chi2 " << a.mean << " (dof 9)");
  REQUIRE(a.count >= 170);
  CHECK(std::abs(a.mean - 9.0) < tolerance);
  // Over 0.05 s (10 samples) the preintegrated covariance is ~8% pessimistic: midpoint steps share
  // their end samples' noise, which the per-step discretization counts twice at the window's ends
  // (variance (N - 1/2)/N of the model's for the rotation and velocity). Measured 8.31 +- 0.09.
  const auto a_short = summarize_imu_chi2(make_imu_check_intervals(still.samples, still.truth, 0.05, o.noise, o.gravity_w), ImuErrorModel{});
  WARN("no bias walk, 0.05 s: " << a_short.count << " intervals, mean chi2 " << a_short.mean << " +- " << a_short.sem);
  // Same seed, same draws: the figure is reproducible, and a change beyond 3 of its standard errors
  // (about 3%) is a change of the preintegration or the synthesis.
  CHECK(std::abs(a_short.mean - 8.31) < 3.0 * a_short.sem);
  CHECK(a_short.sem < 0.15);

  o.noise.gyro_random_walk = 10 * 1.9393e-05;
  o.noise.accel_random_walk = 10 * 3.0e-3;
  const auto walking = sim::synthesize_imu(s, t0, t1, o);
  const auto intervals = make_imu_check_intervals(walking.samples, walking.truth, 0.5, o.noise, o.gravity_w);
  ImuErrorModel walk;
  walk.gyro_walk = o.noise.gyro_random_walk;
  walk.accel_walk = o.noise.accel_random_walk;
  const auto with = summarize_imu_chi2(intervals, walk), without = summarize_imu_chi2(intervals, ImuErrorModel{});
  WARN("simulated IMU, bias walk 10x EuRoC: mean chi2 " << with.mean << " with the in-interval walk term, " << without.mean << " without");
  CHECK(std::abs(with.mean - 9.0) < tolerance);
  CHECK(without.mean > 9.0 + 5 * tolerance);
  // Over 0.05 s (10 samples, 5 trapezoid steps) the walk adds ~16% to the velocity variance; a
  // left-point sum overstates it by ~30% there. The white-noise draws are the same as without the
  // walk (same seed), so the walk term must bring the chi2 back to that run's (a paired comparison).
  const auto short_intervals = make_imu_check_intervals(walking.samples, walking.truth, 0.05, o.noise, o.gravity_w);
  const auto with_short = summarize_imu_chi2(short_intervals, walk), without_short = summarize_imu_chi2(short_intervals, ImuErrorModel{});
  WARN("0.05 s: " << with_short.count << " intervals, mean chi2 " << with_short.mean << " with the walk term, " << without_short.mean
                  << " without; " << a_short.mean << " without any walk");
  CHECK(std::abs(with_short.mean - a_short.mean) < 0.15);
  CHECK(without_short.mean - a_short.mean > 0.5);
  // The maximum-likelihood fit recovers the walk densities it was not given.
  const ImuErrorModel fit = fit_imu_error_model(intervals, ImuErrorModel{}, ImuErrorModel::kGyroWalk | ImuErrorModel::kAccelWalk).model;
  WARN("fitted walk: gyro " << fit.gyro_walk << ", accel " << fit.accel_walk);
  CHECK(fit.gyro_walk == Approx(walk.gyro_walk).epsilon(0.3));
  CHECK(fit.accel_walk == Approx(walk.accel_walk).epsilon(0.3));
}

TEST_CASE("IMU consistency check: errors of the reference states enter through the factor's Jacobians", "[tools][sim][imu]") {
  // Perturb the simulator's true states by known attitude and velocity errors (independent per
  // state): the chi2 with those terms in the model must be 9 again, and the fit must find them.
  const SplineTrajectory s = motion();
  auto o = options();
  o.noise.gyro_random_walk = 0.0;
  o.noise.accel_random_walk = 0.0;
  o.seed = 12;
  const int64_t t0 = s.start_ns(), t1 = t0 + 90'000'000'000LL;
  auto imu = sim::synthesize_imu(s, t0, t1, o);
  const double s_att = 2e-4, s_vel = 3e-3;
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  for (auto& x : imu.truth) {
    Vec6 d = Vec6::Zero();
    for (int k = 3; k < 6; ++k) d[k] = s_att * n01(rng);
    x.T_w_b = x.T_w_b.plus(d);
    for (int k = 0; k < 3; ++k) x.v_w[k] += s_vel * n01(rng);
  }
  std::vector<ImuCheckInterval> intervals;
  for (const double len : {0.1, 0.5}) {
    const auto v = make_imu_check_intervals(imu.samples, imu.truth, len, o.noise, o.gravity_w);
    intervals.insert(intervals.end(), v.begin(), v.end());
  }
  ImuErrorModel truth;
  truth.ref_attitude_rad = s_att;
  truth.ref_velocity_m_s = s_vel;
  const auto with = summarize_imu_chi2(intervals, truth), without = summarize_imu_chi2(intervals, ImuErrorModel{});
  WARN("perturbed states, " << with.count << " intervals: mean chi2 " << with.mean << " with the state terms, " << without.mean << " without");
  // 3 standard errors over 1080 intervals: +-0.39 (neighbouring intervals share a state, so a little wider)
  CHECK(std::abs(with.mean - 9.0) < 0.6);
  CHECK(without.mean > 20.0);
  const ImuErrorModel fit = fit_imu_error_model(intervals, ImuErrorModel{}, ImuErrorModel::kRefAttitude | ImuErrorModel::kRefVelocity).model;
  WARN("fitted: attitude " << fit.ref_attitude_rad << " rad, velocity " << fit.ref_velocity_m_s << " m/s");
  CHECK(fit.ref_attitude_rad == Approx(s_att).epsilon(0.1));
  CHECK(fit.ref_velocity_m_s == Approx(s_vel).epsilon(0.1));
}
