// IMU preintegration and factors: noise-free reproduction of an analytic trajectory, Monte-Carlo
// covariance, bias Jacobians and factor Jacobians (real-data consistency: test_imu_consistency.cpp).
#include <filesystem>
#include <random>

#include "common/numeric.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/spline.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/factors/imu_factor.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {

const Vec3 kG = default_gravity();

/// A smooth analytic motion: position, velocity, acceleration and rotation in closed form; the body
/// rate from a central difference on SO3 (error ~1e-10 rad/s).
struct AnalyticMotion {
  Vec3 p(double t) const { return Vec3(std::sin(1.3 * t), 2.0 * std::cos(0.7 * t), 0.5 * std::sin(2.0 * t)); }
  Vec3 v(double t) const { return Vec3(1.3 * std::cos(1.3 * t), -1.4 * std::sin(0.7 * t), std::cos(2.0 * t)); }
  Vec3 a(double t) const { return Vec3(-1.69 * std::sin(1.3 * t), -0.98 * std::cos(0.7 * t), -2.0 * std::sin(2.0 * t)); }
  SO3 R(double t) const { return SO3::exp(Vec3(0.4 * std::sin(t), 0.3 * std::cos(1.5 * t), 0.8 * t)); }
  Vec3 gyro(double t) const {
    const double h = 1e-5;
    return (R(t - h).inverse() * R(t + h)).log() / (2.0 * h);
  }
  Vec3 accel(double t) const { return R(t).inverse() * (a(t) - kG); }
};

ImuNoise euroc_noise() { return {1.6968e-04, 2.0e-3, 1.9393e-05, 3.0e-3}; }

/// Preintegrate the analytic motion over [t0, t0 + T] at rate hz, with optional white noise.
ImuPreintegration integrate_motion(const AnalyticMotion& m, double t0, double T, double hz, const ImuNoise& noise,
                                   std::mt19937* rng = nullptr, const Vec3& bg = Vec3::Zero(), const Vec3& ba = Vec3::Zero()) {
  ImuPreintegration pre(bg, ba, noise);
  const int n = static_cast<int>(std::lround(T * hz));
  const double dt = T / n;
  std::normal_distribution<double> N(0.0, 1.0);
  auto sample = [&](double t, Vec3* w, Vec3* acc) {
    *w = m.gyro(t) + bg;
    *acc = m.accel(t) + ba;
    if (rng) {
      const double sg = noise.gyro_noise_density / std::sqrt(dt), sa = noise.accel_noise_density / std::sqrt(dt);
      *w += sg * Vec3(N(*rng), N(*rng), N(*rng));
      *acc += sa * Vec3(N(*rng), N(*rng), N(*rng));
    }
  };
  Vec3 w0, a0, w1, a1;
  sample(t0, &w0, &a0);
  for (int k = 0; k < n; ++k) {
    sample(t0 + (k + 1) * dt, &w1, &a1);
    pre.integrate(dt, w0, a0, w1, a1);
    w0 = w1, a0 = a1;
  }
  return pre;
}

/// Ground-truth deltas of the motion between t0 and t1.
void true_deltas(const AnalyticMotion& m, double t0, double t1, SO3* dR, Vec3* dv, Vec3* dp) {
  const double dt = t1 - t0;
  const Mat3 RiT = m.R(t0).inverse().matrix();
  *dR = m.R(t0).inverse() * m.R(t1);
  *dv = RiT * (m.v(t1) - m.v(t0) - kG * dt);
  *dp = RiT * (m.p(t1) - m.p(t0) - m.v(t0) * dt - 0.5 * kG * dt * dt);
}

Vec9 error_state(const ImuPreintegration& ref, const ImuPreintegration& x) {
  Vec9 e;
  e.head<3>() = (ref.delta_R().inverse() * x.delta_R()).log();
  e.segment<3>(3) = x.delta_v() - ref.delta_v();
  e.tail<3>() = x.delta_p() - ref.delta_p();
  return e;
}

}  // namespace

TEST_CASE("Noise-free IMU reproduces the true relative motion over 1 s", "[factors][imu]") {
  const AnalyticMotion m;
  for (double t0 : {0.0, 1.7, 4.2}) {
    const ImuPreintegration pre = integrate_motion(m, t0, 1.0, 200.0, euroc_noise());
    SO3 dR;
    Vec3 dv, dp;
    true_deltas(m, t0, t0 + 1.0, &dR, &dv, &dp);
    const double e_rot = (dR.inverse() * pre.delta_R()).log().norm();
    const double e_pos = (pre.delta_p() - dp).norm();
    const double e_vel = (pre.delta_v() - dv).norm();
    INFO("t0 " << t0 << ": rotation " << e_rot << " rad, position " << e_pos << " m, velocity " << e_vel << " m/s");
    CHECK(pre.dt_s() == Approx(1.0).epsilon(1e-12));
    CHECK(e_rot < 1e-5);
    CHECK(e_pos < 1e-4);
    CHECK(e_vel < 1e-4);
  }
}

TEST_CASE("Propagated covariance matches Monte-Carlo within 10%", "[factors][imu][covariance]") {
  const AnalyticMotion m;
  const ImuNoise noise = euroc_noise();
  const ImuPreintegration ref = integrate_motion(m, 0.5, 0.5, 200.0, noise);
  std::mt19937 rng(42);
  const int n = 3000;
  Mat9 C = Mat9::Zero();
  for (int i = 0; i < n; ++i) {
    const Vec9 e = error_state(ref, integrate_motion(m, 0.5, 0.5, 200.0, noise, &rng));
    C += e * e.transpose();
  }
  C /= n;
  const Mat9& P = ref.covariance();
  for (int k = 0; k < 9; ++k) {
    CAPTURE(k, C(k, k), P(k, k));
    CHECK(C(k, k) / P(k, k) == Approx(1.0).margin(0.10));
  }
  // Whole matrix, normalized by the diagonal (correlations): off-diagonal structure too.
  const Eigen::Matrix<double, 9, 1> s = P.diagonal().cwiseSqrt().cwiseInverse();
  const Mat9 Cn = s.asDiagonal() * C * s.asDiagonal(), Pn = s.asDiagonal() * P * s.asDiagonal();
  INFO("normalized empirical\n" << Cn << "\npropagated\n" << Pn);
  CHECK((Cn - Pn).cwiseAbs().maxCoeff() < 0.10);
}

TEST_CASE("Bias Jacobians match re-integration at perturbed biases", "[factors][imu]") {
  const AnalyticMotion m;
  const Vec3 bg(0.01, -0.02, 0.015), ba(0.1, -0.05, 0.2);
  const ImuPreintegration pre = integrate_motion(m, 0.3, 0.8, 200.0, euroc_noise(), nullptr, bg, ba);
  auto reint = [&](const Vec3& g, const Vec3& a) {
    ImuPreintegration p = pre;
    p.reintegrate(g, a);
    return p;
  };
  const auto nR = test::numeric_jacobian<3, 3>([&](const Vec3& d) { return Vec3((pre.delta_R().inverse() * reint(bg + d, ba).delta_R()).log()); }, 1e-6);
  const auto nvg = test::numeric_jacobian<3, 3>([&](const Vec3& d) { return Vec3(reint(bg + d, ba).delta_v() - pre.delta_v()); }, 1e-6);
  const auto nva = test::numeric_jacobian<3, 3>([&](const Vec3& d) { return Vec3(reint(bg, ba + d).delta_v() - pre.delta_v()); }, 1e-6);
  const auto npg = test::numeric_jacobian<3, 3>([&](const Vec3& d) { return Vec3(reint(bg + d, ba).delta_p() - pre.delta_p()); }, 1e-6);
  const auto npa = test::numeric_jacobian<3, 3>([&](const Vec3& d) { return Vec3(reint(bg, ba + d).delta_p() - pre.delta_p()); }, 1e-6);
  CHECK_MATRIX_CLOSE(pre.d_R_d_bg(), nR, 1e-6);
  CHECK_MATRIX_CLOSE(pre.d_v_d_bg(), nvg, 1e-6);
  CHECK_MATRIX_CLOSE(pre.d_v_d_ba(), nva, 1e-6);
  CHECK_MATRIX_CLOSE(pre.d_p_d_bg(), npg, 1e-6);
  CHECK_MATRIX_CLOSE(pre.d_p_d_ba(), npa, 1e-6);
  // First-order correction against re-integration for a small bias change.
  const Vec3 dbg(2e-4, -1e-4, 3e-4), dba(2e-3, 1e-3, -2e-3);
  const ImuPreintegration r = reint(bg + dbg, ba + dba);
  CHECK((pre.corrected_R(bg + dbg).inverse() * r.delta_R()).log().norm() < 1e-7);
  CHECK((pre.corrected_v(bg + dbg, ba + dba) - r.delta_v()).norm() < 1e-6);
  CHECK((pre.corrected_p(bg + dbg, ba + dba) - r.delta_p()).norm() < 1e-6);
  CHECK(pre.needs_reintegration(bg + Vec3(2e-3, 0, 0), ba));
  CHECK_FALSE(pre.needs_reintegration(bg + dbg, ba + dba));
}

TEST_CASE("IMU factor Jacobians match numeric differentiation", "[factors][imu]") {
  const AnalyticMotion m;
  const Vec3 bg0(0.01, -0.02, 0.015), ba0(0.1, -0.05, 0.2);
  auto pre = std::make_shared<ImuPreintegration>(integrate_motion(m, 0.3, 0.5, 200.0, euroc_noise(), nullptr, bg0, ba0));
  const ImuFactor f(pre);
  std::mt19937 g(5);
  std::normal_distribution<double> n(0.0, 1.0);
  for (double angle : {1e-9, 0.3, 2.9}) {
    for (int trial = 0; trial < 3; ++trial) {
      CAPTURE(angle, trial);
      const SE3 Ti(SO3::exp(angle * Vec3(n(g), n(g), n(g)).normalized()), Vec3(n(g), n(g), n(g)));
      const SE3 Tj = Ti * SE3(SO3::exp(Vec3(0.1 * n(g), 0.1 * n(g), 0.1 * n(g))), Vec3(n(g), n(g), n(g)));
      std::vector<std::vector<double>> x(5);
      x[0].resize(7), x[3].resize(7);
      store_se3(Ti, x[0].data());
      store_se3(Tj, x[3].data());
      x[1] = {n(g), n(g), n(g)};
      x[2] = {bg0.x() + 1e-3 * n(g), bg0.y() + 1e-3 * n(g), bg0.z() + 1e-3 * n(g), ba0.x() + 1e-2 * n(g), ba0.y(), ba0.z()};
      x[4] = {n(g), n(g), n(g)};
      auto eval = [&](const std::vector<std::vector<double>>& y, double* r, double* const* J) {
        const double* p[5] = {y[0].data(), y[1].data(), y[2].data(), y[3].data(), y[4].data()};
        return f.evaluate(p, r, J);
      };
      Vec9 r0;
      Eigen::Matrix<double, 9, 6, Eigen::RowMajor> J0, J2, J3;
      Eigen::Matrix<double, 9, 3, Eigen::RowMajor> J1, J4;
      double* J[5] = {J0.data(), J1.data(), J2.data(), J3.data(), J4.data()};
      REQUIRE(eval(x, r0.data(), J));
      const int dims[5] = {6, 3, 6, 6, 3};
      const Eigen::MatrixXd analytic[5] = {J0, J1, J2, J3, J4};
      for (int k = 0; k < 5; ++k) {
        Eigen::MatrixXd num(9, dims[k]);
        for (int c = 0; c < dims[k]; ++c) {
          Vec9 rp, rm;
          for (double sign : {1.0, -1.0}) {
            auto y = x;
            if (k == 0 || k == 3) {
              Vec6 d = Vec6::Zero();
              d[c] = sign * 1e-6;
              store_se3(load_se3(x[static_cast<std::size_t>(k)].data()).plus(d), y[static_cast<std::size_t>(k)].data());
            } else {
              y[static_cast<std::size_t>(k)][static_cast<std::size_t>(c)] += sign * 1e-6;
            }
            REQUIRE(eval(y, sign > 0 ? rp.data() : rm.data(), nullptr));
          }
          num.col(c) = (rp - rm) / 2e-6;
        }
        CAPTURE(k);
        CHECK_MATRIX_CLOSE(analytic[k], num, 1e-5);
      }
    }
  }
}

TEST_CASE("IMU factor is zero at the true states and the bias random walk factor is exact", "[factors][imu]") {
  const AnalyticMotion m;
  auto pre = std::make_shared<ImuPreintegration>(integrate_motion(m, 1.0, 0.5, 200.0, euroc_noise()));
  const ImuFactor f(pre);
  double Ti[7], Tj[7];
  store_se3(SE3(m.R(1.0), m.p(1.0)), Ti);
  store_se3(SE3(m.R(1.5), m.p(1.5)), Tj);
  const Vec3 vi = m.v(1.0), vj = m.v(1.5);
  const Vec6 b = Vec6::Zero();
  const double* p[5] = {Ti, vi.data(), b.data(), Tj, vj.data()};
  Vec9 r;
  REQUIRE(f.evaluate(p, r.data(), nullptr));
  CHECK(r.norm() < 1e-4);  // the midpoint integration error over 0.5 s (see the noise-free test)

  const BiasRandomWalkFactor rw;
  const Vec6 b0 = Vec6::Constant(0.1), b1 = Vec6::Constant(0.3);
  const double* q[2] = {b0.data(), b1.data()};
  Vec6 rr;
  REQUIRE(rw.evaluate(q, rr.data(), nullptr));
  CHECK((rr - Vec6::Constant(0.2)).norm() < 1e-15);
  const auto C = BiasRandomWalkFactor::covariance(euroc_noise(), 0.5);
  CHECK(C(0, 0) == Approx(1.9393e-05 * 1.9393e-05 * 0.5));
  CHECK(C(5, 5) == Approx(3e-3 * 3e-3 * 0.5));
  const Eigen::MatrixXd L = sqrt_information(pre->covariance());
  CHECK_MATRIX_CLOSE(Eigen::MatrixXd(L.transpose() * L * pre->covariance()), Eigen::MatrixXd::Identity(9, 9), 1e-6);
}

TEST_CASE("Noise-free IMU of a spline fitted to real motion reproduces it over 5 s", "[factors][imu][spline]") {
  Trajectory gt = read_trajectory(fs::path(SULVIO_DATA_DIR) / "euroc" / "V1_01_easy" / "groundtruth_official.txt");
  gt.resize(3000);
  const SplineTrajectory s = SplineTrajectory::fit(gt, 50'000'000);
  const int64_t t0 = s.start_ns() + 100'000'000, t1 = t0 + 5'000'000'000LL;
  std::vector<ImuSample> imu;
  for (int64_t t = t0; t <= t1; t += 5'000'000) imu.push_back(s.imu(t, kG));
  const ImuPreintegration pre = ImuPreintegration::integrate_window(imu, t0, t1, Vec3::Zero(), Vec3::Zero(), euroc_noise());
  const auto a = s.evaluate(t0), b = s.evaluate(t1);
  const Mat3 RiT = a.T_w_b.rotation_matrix().transpose();
  const double dt = 5.0;
  const Vec3 dp = RiT * (b.T_w_b.translation() - a.T_w_b.translation() - a.v_w * dt - 0.5 * kG * dt * dt);
  const double e_rot = ((a.T_w_b.so3().inverse() * b.T_w_b.so3()).inverse() * pre.delta_R()).log().norm();
  const double e_pos = (pre.delta_p() - dp).norm();
  INFO("5 s of V1_01 motion: rotation " << e_rot << " rad, position " << e_pos << " m");
  CHECK(e_rot < 1e-4);
  CHECK(e_pos < 1e-3);
}

TEST_CASE("The reader's IMU window and the preintegration's contract agree: imu_between feeds integrate_window", "[factors][imu]") {
  // Real V1_01: camera stamps fall on IMU stamps; windows that start and end between samples too.
  const EurocDataset ds = EurocDataset::open(fs::path(SULVIO_DATA_DIR) / "euroc" / "V1_01_real_5hz");
  const auto& frames = ds.stereo_frames();
  REQUIRE(frames.size() >= 3);
  const ImuNoise noise = ds.imu_calibration().noise;
  for (std::size_t i = 0; i + 1 < frames.size(); ++i) {
    for (const int64_t shift : {int64_t{0}, int64_t{1'234'567}}) {
      const int64_t t0 = frames[i].t_ns + shift, t1 = frames[i + 1].t_ns - shift;
      const std::vector<ImuSample> imu = ds.imu_between(t0, t1);
      REQUIRE(imu.size() >= 2);
      CHECK(imu.front().t_ns <= t0);
      CHECK(imu.back().t_ns >= t1);
      const ImuPreintegration pre = ImuPreintegration::integrate_window(imu, t0, t1, Vec3::Zero(), Vec3::Zero(), noise);
      CHECK(pre.dt_s() == Approx(static_cast<double>(t1 - t0) * 1e-9).epsilon(1e-12));
    }
  }
}
