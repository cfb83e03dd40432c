// Evaluation metrics on cases whose answer is known in closed form.
#include <random>

#include "common/numeric.hpp"
#include "sulvio/core/metrics.hpp"

using namespace sulvio;

namespace {
constexpr int64_t kT0 = 1403715273000000000LL;
constexpr int64_t kDt = 50'000'000LL;  // 20 Hz

/// A wiggly 3D trajectory with rotation, n poses at 20 Hz.
Trajectory make_gt(int n = 200) {
  Trajectory t;
  for (int i = 0; i < n; ++i) {
    const double s = 0.05 * i;
    const Vec3 p(2.0 * std::cos(s), 1.5 * std::sin(1.3 * s), 0.3 * std::sin(0.7 * s) + 1.0);
    const Vec3 w(0.2 * std::sin(s), 0.1 * std::cos(0.5 * s), s);
    t.push_back({kT0 + i * kDt, SE3(SO3::exp(w), p)});
  }
  return t;
}

Trajectory transform(const Trajectory& in, const SE3& T, double scale = 1.0) {
  Trajectory out;
  for (const auto& p : in) {
    out.push_back({p.t_ns, SE3(T.so3() * p.T_w_b.so3(), scale * (T.so3() * p.T_w_b.translation()) + T.translation())});
  }
  return out;
}
}  // namespace

TEST_CASE("A rigidly moved copy aligns to zero error", "[core][metrics]") {
  const Trajectory gt = make_gt();
  const SE3 T(SO3::exp(Vec3(0.3, -0.5, 1.2)), Vec3(4, -2, 0.5));
  const Trajectory est = transform(gt, T);
  EvalOptions opt;
  opt.align = AlignmentMode::kSE3;
  const EvalResult r = evaluate(gt, est, opt);
  CHECK(r.pairs == gt.size());
  CHECK(r.ate_m.rmse < 1e-12);
  CHECK(r.ate_rot_deg.max < 1e-9);
  CHECK(r.f2f_trans_m.rmse < 1e-12);
  CHECK(r.f2f_rot_deg.rmse < 1e-9);
  for (const auto& p : r.rpe) CHECK(p.trans_m.max < 1e-12);
  // The alignment found is the inverse of T.
  CHECK((r.alignment.apply(T) .matrix() - Mat4::Identity()).norm() < 1e-10);
  // Without alignment the error is the displacement itself.
  opt.align = AlignmentMode::kNone;
  const EvalResult n = evaluate(gt, est, opt);
  CHECK(n.ate_m.rmse > 1.0);
  // Relative motion is invariant to a global transform: f2f is zero without alignment too.
  CHECK(n.f2f_trans_m.rmse < 1e-12);
}

TEST_CASE("A constant world offset gives exactly that error", "[core][metrics]") {
  const Trajectory gt = make_gt();
  const Vec3 c(0.03, -0.04, 0.0);  // |c| = 5 cm
  const Trajectory est = transform(gt, SE3(SO3(), c));
  EvalOptions opt;
  opt.align = AlignmentMode::kNone;
  const EvalResult r = evaluate(gt, est, opt);
  CHECK(r.ate_m.rmse == Approx(0.05).margin(1e-14));
  CHECK(r.ate_m.mean == Approx(0.05).margin(1e-14));
  CHECK(r.ate_m.median == Approx(0.05).margin(1e-14));
  CHECK(r.ate_m.max == Approx(0.05).margin(1e-14));
  CHECK(r.ate_m.std < 1e-14);
  CHECK(r.f2f_trans_m.rmse < 1e-14);
  // posyaw, se3 and sim3 all remove a pure translation.
  for (AlignmentMode m : {AlignmentMode::kPosYaw, AlignmentMode::kSE3, AlignmentMode::kSim3}) {
    opt.align = m;
    CHECK(evaluate(gt, est, opt).ate_m.rmse < 1e-12);
  }
}

TEST_CASE("Sim3 removes scale but SE3 does not, posyaw removes yaw only", "[core][metrics]") {
  const Trajectory gt = make_gt();
  EvalOptions opt;
  const SE3 yaw(SO3::exp(Vec3(0, 0, 0.8)), Vec3(1, 2, 3));
  const Trajectory scaled = transform(gt, yaw, 1.7);
  opt.align = AlignmentMode::kSim3;
  const EvalResult s = evaluate(gt, scaled, opt);
  CHECK(s.ate_m.rmse < 1e-12);
  CHECK(s.alignment.scale == Approx(1.0 / 1.7).epsilon(1e-12));
  CHECK(s.f2f_trans_m.rmse < 1e-12);  // f2f is computed after alignment
  opt.align = AlignmentMode::kSE3;
  CHECK(evaluate(gt, scaled, opt).ate_m.rmse > 0.1);

  opt.align = AlignmentMode::kPosYaw;
  CHECK(evaluate(gt, transform(gt, yaw), opt).ate_m.rmse < 1e-12);
  const SE3 roll(SO3::exp(Vec3(0.2, 0, 0)), Vec3::Zero());
  CHECK(evaluate(gt, transform(gt, roll), opt).ate_m.rmse > 0.01);
}

TEST_CASE("Frame-to-frame RPE follows the paper's definition", "[core][metrics]") {
  // Ground truth: 1 m steps along x. Estimate: 1.1 m steps and 1 degree of extra yaw per step.
  Trajectory gt, est;
  SE3 Te;
  const SE3 step_e(SO3::exp(Vec3(0, 0, M_PI / 180.0)), Vec3(1.1, 0, 0));
  for (int i = 0; i < 30; ++i) {
    gt.push_back({kT0 + i * kDt, SE3(SO3(), Vec3(i, 0, 0))});
    est.push_back({kT0 + i * kDt, Te});
    Te = Te * step_e;
  }
  EvalOptions opt;
  opt.align = AlignmentMode::kNone;
  opt.rpe_distances_m = {2.0};
  const EvalResult r = evaluate(gt, est, opt);
  CHECK(r.f2f_trans_m.count == 29);
  CHECK(r.f2f_trans_m.rmse * 100.0 == Approx(10.0).epsilon(1e-12));  // cm
  CHECK(r.f2f_rot_deg.rmse == Approx(1.0).epsilon(1e-10));
  CHECK(r.f2f_rot_deg.max == Approx(1.0).epsilon(1e-10));
  // RPE over 2 m: two steps. E = rel_gt^-1 rel_est with rel_est = step_e^2.
  REQUIRE(r.rpe.size() == 1);
  const SE3 E = SE3(SO3(), Vec3(2, 0, 0)).inverse() * step_e * step_e;
  CHECK(r.rpe[0].trans_m.count == 28);
  CHECK(r.rpe[0].trans_m.rmse == Approx(E.translation().norm()).epsilon(1e-12));
  CHECK(r.rpe[0].rot_deg.rmse == Approx(2.0).epsilon(1e-10));
}

TEST_CASE("Association follows evo: shorter list first, nearest within max_diff", "[core][metrics]") {
  Trajectory a, b;
  for (int i = 0; i < 10; ++i) a.push_back({kT0 + i * kDt, SE3()});
  // b: 4 stamps, one exactly at max_diff, one beyond, one halfway (tie -> earlier).
  for (int64_t off : std::vector<int64_t>{3'000'000, 10'000'000 + kDt, 2 * kDt + 10'000'001, 5 * kDt + kDt / 2}) {
    b.push_back({kT0 + off, SE3()});
  }
  const Association as = associate(a, b, 10'000'000LL);
  REQUIRE(as.size() == 2);
  CHECK(as[0] == std::make_pair<std::size_t, std::size_t>(0, 0));
  CHECK(as[1] == std::make_pair<std::size_t, std::size_t>(1, 1));  // |dt| == max_diff is kept
  // The halfway stamp is 25 ms away from both neighbours: beyond 10 ms, dropped. With 30 ms: earlier.
  const Association wide = associate(a, b, 30'000'000LL);
  REQUIRE(wide.size() == 4);
  CHECK(wide[3].first == 5);
  // Symmetric in the roles: (gt, est) indices are reported the right way round.
  const Association swapped = associate(b, a, 10'000'000LL);
  REQUIRE(swapped.size() == 2);
  CHECK(swapped[1] == std::make_pair<std::size_t, std::size_t>(1, 1));
}

TEST_CASE("Umeyama recovers a similarity from noisy points within the noise", "[core][metrics]") {
  std::mt19937 g(7);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<Vec3> est, gt;
  const SO3 R = SO3::exp(Vec3(0.4, -1.1, 2.0));
  const Vec3 t(3, -1, 2);
  const double s = 0.6;
  for (int i = 0; i < 2000; ++i) {
    const Vec3 p(3 * n(g), 3 * n(g), 3 * n(g));
    est.push_back(p);
    gt.push_back(s * (R * p) + t + 1e-3 * Vec3(n(g), n(g), n(g)));
  }
  const Alignment a = align_trajectories(AlignmentMode::kSim3, est, gt);
  CHECK(std::abs(a.scale - s) < 1e-4);
  CHECK(rotation_angle(a.R, R) < 1e-4);
  CHECK((a.t - t).norm() < 1e-3);
}

TEST_CASE("Statistics follow numpy (population std, averaged median)", "[core][metrics]") {
  const ErrorStats s = compute_stats({1.0, 2.0, 3.0, 4.0});
  CHECK(s.mean == 2.5);
  CHECK(s.median == 2.5);
  CHECK(s.rmse == Approx(std::sqrt(7.5)));
  CHECK(s.std == Approx(std::sqrt(1.25)));
  CHECK(s.min == 1.0);
  CHECK(s.max == 4.0);
}

TEST_CASE("Alignment of too few or collinear points keeps the identity rotation", "[core][metrics]") {
  const std::vector<Vec3> est = {Vec3(0, 0, 0), Vec3(1, 0, 0)};
  const std::vector<Vec3> gt = {Vec3(5, 1, 0), Vec3(6, 1, 0)};
  const Alignment a = align_trajectories(AlignmentMode::kSE3, est, gt);
  CHECK(rotation_angle(a.R, SO3()) < 1e-15);
  CHECK(a.t.isApprox(Vec3(5, 1, 0)));
  const std::vector<Vec3> line_e = {Vec3(0, 0, 0), Vec3(1, 1, 1), Vec3(2, 2, 2)};
  const Alignment b = align_trajectories(AlignmentMode::kSim3, line_e, line_e);
  CHECK(rotation_angle(b.R, SO3()) < 1e-15);
  CHECK(b.scale == 1.0);
}
