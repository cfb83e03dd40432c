// IMU synthesis: noise-free samples are the spline's; noise and bias random walks have the densities'
// statistics; the same seed gives the same samples.
#include "common/imu_chi2.hpp"
#include "common/numeric.hpp"
#include "sim/imu_synthesis.hpp"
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
  // The consistency check that issue 5's real-data test cannot give (the Vicon truth is itself
  // noisy): with exact truth, residuals over 0.5 s whitened by the propagated covariance must have
  // mean chi2 9. Bias random walk is switched off, as the preintegration covariance leaves it to the
  // bias factor.
  const SplineTrajectory s = motion();
  auto o = options();
  o.noise.gyro_random_walk = 0.0;
  o.noise.accel_random_walk = 0.0;
  o.seed = 11;
  const int64_t t0 = s.start_ns(), t1 = t0 + 90'000'000'000LL;
  const auto imu = sim::synthesize_imu(s, t0, t1, o);
  std::vector<double> chi2;
  for (std::size_t i = 0; i + 100 < imu.truth.size(); i += 100) {
    const double c = test::imu_chi2(imu.samples, imu.truth[i], imu.truth[i + 100], o.noise, o.gravity_w);
    REQUIRE(c >= 0.0);
    chi2.push_back(c);
  }
  double mean = 0.0;
  for (double c : chi2) mean += c;
  mean /= static_cast<double>(chi2.size());
  WARN("simulated IMU, " << chi2.size() << " intervals of 0.5 s: mean chi2 " << mean << " (dof 9)");
  REQUIRE(chi2.size() >= 170);
  // 3 standard errors of the mean of chi2(9) over 179 intervals: +-0.95.
  CHECK(mean > 9.0 - 0.95);
  CHECK(mean < 9.0 + 0.95);
}
