// Solver: the Schur-complement step against a dense solve of the full normal equations, LM
// convergence to the known truth, degenerate problems, covariances, robust losses, threads.
#include <Eigen/Dense>
#include <algorithm>
#include <random>

#include "common/numeric.hpp"
#include "common/synthetic_ba.hpp"
#include "linear_system.hpp"
#include "sulvio/factors/snavely.hpp"
#include "sulvio/solver/solver.hpp"

using namespace sulvio;
using namespace sulvio::solver;
using sulvio::test::make_synthetic_ba;

namespace {

/// Column layout used by LinearSystem: reduced variables (not eliminated, not constant) in id
/// order, then eliminated ones in id order.
std::vector<int> column_order(const Problem& pb, const Values& v) {
  std::vector<int> order;
  for (VarId i = 0; i < v.size(); ++i)
    if (!v.is_removed(i) && !v.is_constant(i) && !pb.eliminate(i)) order.push_back(i);
  for (VarId i = 0; i < v.size(); ++i)
    if (!v.is_removed(i) && !v.is_constant(i) && pb.eliminate(i)) order.push_back(i);
  return order;
}

/// Dense J (whitened) and r, assembled independently of LinearSystem.
void dense_jacobian(const Problem& pb, const Values& v, Eigen::MatrixXd* J, Eigen::VectorXd* r) {
  const auto order = column_order(pb, v);
  std::vector<int> col(static_cast<std::size_t>(v.size()), -1);
  int n = 0;
  for (int id : order) col[static_cast<std::size_t>(id)] = n, n += v.tangent_dim(id);
  int m = 0;
  for (const auto& f : pb.factors()) m += f.active() ? f.factor->residual_dim() : 0;
  J->setZero(m, n);
  r->setZero(m);
  int row = 0;
  for (const auto& f : pb.factors()) {
    if (!f.active()) continue;
    const int rd = f.factor->residual_dim();
    std::vector<const double*> params;
    std::vector<std::vector<double>> jac;
    std::vector<double*> jp;
    for (std::size_t k = 0; k < f.vars.size(); ++k) {
      params.push_back(v.data(f.vars[k]));
      jac.emplace_back(static_cast<std::size_t>(rd * v.tangent_dim(f.vars[k])));
    }
    for (auto& j : jac) jp.push_back(j.data());
    Eigen::VectorXd res(rd);
    REQUIRE(f.factor->evaluate(params.data(), res.data(), jp.data()));
    const Eigen::MatrixXd L = f.sqrt_info.size() ? f.sqrt_info : Eigen::MatrixXd::Identity(rd, rd);
    r->segment(row, rd) = L * res;
    for (std::size_t k = 0; k < f.vars.size(); ++k) {
      const int c = col[static_cast<std::size_t>(f.vars[k])];
      if (c < 0) continue;
      const int td = v.tangent_dim(f.vars[k]);
      const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Jk(jac[k].data(), rd, td);
      J->block(row, c, rd, td) = L * Jk;
    }
    row += rd;
  }
}

/// The LM step of the style of Ceres, computed densely: scale s = 1/(1+|J_col|), D = clamp(diag
/// (Js'Js)), (Js'Js + D/radius) y = -Js'r, delta = s .* y.
Eigen::VectorXd dense_step(const Eigen::MatrixXd& J, const Eigen::VectorXd& r, double inv_radius) {
  const Eigen::VectorXd s = (1.0 + J.colwise().norm().array()).inverse().matrix().transpose();
  const Eigen::MatrixXd Js = J * s.asDiagonal();
  Eigen::MatrixXd H = Js.transpose() * Js;
  const Eigen::VectorXd D = H.diagonal().cwiseMax(1e-6).cwiseMin(1e32);
  H.diagonal() += inv_radius * D;
  const Eigen::VectorXd y = H.ldlt().solve(-Js.transpose() * r);
  return s.cwiseProduct(y);
}

/// One step of a LinearSystem at values (Jacobi scale computed there): cost, step, model decrease.
struct SchurStep {
  double cost = 0.0, model_change = 0.0;
  Eigen::VectorXd delta;
};
SchurStep linearize_and_step(LinearSystem& sys, const Values& values, double inv_radius) {
  SchurStep st;
  REQUIRE(sys.linearize(values, &st.cost, true));
  REQUIRE(sys.solve(inv_radius, &st.delta, &st.model_change, nullptr) == LinearSystem::SolveStatus::kOk);
  return st;
}

/// A BA problem with the gauge fixed (two poses constant), plus a pose prior (plain factor) and a
/// point prior (generic landmark kernel), so every accumulation path is used.
test::SyntheticBa gauge_fixed_problem(unsigned seed) {
  auto ba = make_synthetic_ba(6, 40, 0.02, 0.05, seed);
  ba.values.set_se3(ba.poses[0], ba.true_poses[0]);
  ba.values.set_se3(ba.poses[1], ba.true_poses[1]);
  ba.values.set_constant(ba.poses[0]);
  ba.values.set_constant(ba.poses[1]);
  Eigen::MatrixXd L = Eigen::MatrixXd::Identity(6, 6) * 30.0;
  L(0, 1) = 3.0;  // a full (non-diagonal) square-root information
  ba.problem.add_factor(std::make_shared<test::PosePriorFactor>(ba.true_poses[3]), {ba.poses[3]}, L);
  ba.problem.add_factor(std::make_shared<test::PointPriorFactor>(ba.true_points[5]), {ba.points[5]},
                        Eigen::MatrixXd::Identity(3, 3) * 2.0);
  return ba;
}

}  // namespace

TEST_CASE("Schur step equals the dense solve of the full normal equations", "[solver][schur]") {
  for (LinearSolverType backend : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
    for (double inv_radius : {0.0, 1e-4, 1e-1}) {
      CAPTURE(to_string(backend), inv_radius);
      auto ba = gauge_fixed_problem(3);
      SolverOptions opt;
      opt.linear_solver = backend;
      LinearSystem sys(ba.problem, ba.values, opt);
      REQUIRE(sys.backend() == backend);
      const auto [cost, model_change, delta] = linearize_and_step(sys, ba.values, inv_radius);
      Eigen::MatrixXd J;
      Eigen::VectorXd r;
      dense_jacobian(ba.problem, ba.values, &J, &r);
      CHECK(cost == Approx(0.5 * r.squaredNorm()).epsilon(1e-12));
      const Eigen::VectorXd ref = dense_step(J, r, inv_radius);
      REQUIRE(delta.size() == ref.size());
      CHECK((delta - ref).norm() <= 1e-9 * ref.norm());
      // Model decrease: cost - 1/2 |r + J delta|^2.
      CHECK(model_change == Approx(0.5 * r.squaredNorm() - 0.5 * (r + J * delta).squaredNorm()).epsilon(1e-9));
    }
  }
}

TEST_CASE("LM converges from a perturbed start to the true solution", "[solver][lm]") {
  for (LinearSolverType backend : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
    CAPTURE(to_string(backend));
    auto ba = make_synthetic_ba(8, 120, 0.05, 0.2, 5);
    // Fix the gauge with the true first two poses.
    ba.values.set_se3(ba.poses[0], ba.true_poses[0]);
    ba.values.set_se3(ba.poses[1], ba.true_poses[1]);
    ba.values.set_constant(ba.poses[0]);
    ba.values.set_constant(ba.poses[1]);
    SolverOptions opt;
    opt.linear_solver = backend;
    opt.function_tolerance = 0.0;
    opt.parameter_tolerance = 1e-14;
    opt.max_iterations = 100;
    Solver solver(ba.problem, ba.values, opt);
    const SolverSummary s = solver.solve();
    INFO(s.brief());
    CHECK(s.termination == Termination::kConvergence);
    CHECK(s.initial_cost > 1e3);
    CHECK(s.final_cost < 1e-16);
    for (std::size_t i = 0; i < ba.poses.size(); ++i) {
      CHECK((ba.values.se3(ba.poses[i]).minus(ba.true_poses[i])).norm() < 1e-8);
    }
    for (std::size_t j = 0; j < ba.points.size(); ++j) {
      CHECK((ba.values.vector(ba.points[j]) - ba.true_points[j]).norm() < 1e-8);
    }
    // Phase times are filled.
    CHECK(s.times.linearize_s > 0.0);
    CHECK(s.times.factorize_s > 0.0);
    CHECK(s.per_iteration.size() == static_cast<std::size_t>(s.iterations) + 1);
  }
}

TEST_CASE("Gauss-Newton converges on a gauge-fixed problem", "[solver][gn]") {
  auto ba = gauge_fixed_problem(9);
  SolverOptions opt;
  opt.algorithm = Algorithm::kGaussNewton;
  opt.max_iterations = 30;
  Solver solver(ba.problem, ba.values, opt);
  const SolverSummary s = solver.solve();
  INFO(s.brief());
  CHECK(s.termination == Termination::kConvergence);
  CHECK(s.final_cost < 1e-12 * s.initial_cost);
}

TEST_CASE("Gauge freedom ends in a clean summary, never NaN", "[solver][degenerate]") {
  SECTION("Gauss-Newton reports rank deficiency") {
    auto ba = make_synthetic_ba(5, 30, 0.02, 0.05, 11);  // nothing held constant: 7-dof gauge
    SolverOptions opt;
    opt.algorithm = Algorithm::kGaussNewton;
    const std::vector<double> before = ba.values.raw();
    Solver solver(ba.problem, ba.values, opt);
    const SolverSummary s = solver.solve();
    INFO(s.brief());
    CHECK(s.termination == Termination::kRankDeficient);
    CHECK_THAT(s.message, Catch::Contains("singular"));
    CHECK(ba.values.raw() == before);
    Eigen::MatrixXd cov;
    CHECK_FALSE(solver.marginal_covariance(ba.poses[2], &cov));
  }
  SECTION("LM's damping handles it") {
    auto ba = make_synthetic_ba(5, 30, 0.02, 0.05, 11);
    Solver solver(ba.problem, ba.values, {});
    const SolverSummary s = solver.solve();
    INFO(s.brief());
    CHECK(s.termination == Termination::kConvergence);
    CHECK(std::isfinite(s.final_cost));
    CHECK(s.final_cost < 1e-10);
    for (double x : ba.values.raw()) REQUIRE(std::isfinite(x));
  }
  SECTION("A point seen by one camera only (rank-deficient landmark)") {
    auto ba = gauge_fixed_problem(2);
    const VarId lonely = ba.values.add_vector(Vec3(0.1, 0.2, 0.3));
    ba.problem.set_eliminate(lonely);
    ba.problem.add_factor(std::make_shared<test::PinholeSe3Factor>(Vec2(300, 200), 400.0, Vec2(320, 240)), {ba.poses[2], lonely});
    SolverOptions opt;
    opt.algorithm = Algorithm::kGaussNewton;
    const SolverSummary s = Solver(ba.problem, ba.values, opt).solve();
    CHECK(s.termination == Termination::kRankDeficient);
    const SolverSummary l = Solver(ba.problem, ba.values, {}).solve();
    INFO(l.brief());
    CHECK(l.termination == Termination::kConvergence);
    for (double x : ba.values.raw()) REQUIRE(std::isfinite(x));
  }
}

TEST_CASE("Marginal covariances equal the dense inverse of J'J", "[solver][covariance]") {
  for (LinearSolverType backend : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
    CAPTURE(to_string(backend));
    auto ba = gauge_fixed_problem(4);
    SolverOptions opt;
    opt.linear_solver = backend;
    Solver solver(ba.problem, ba.values, opt);
    solver.solve();
    Eigen::MatrixXd J;
    Eigen::VectorXd r;
    dense_jacobian(ba.problem, ba.values, &J, &r);
    const Eigen::MatrixXd Sigma = (J.transpose() * J).inverse();
    // Columns: reduced poses 2..5 (6 each), then the points (3 each).
    Eigen::MatrixXd cov;
    REQUIRE(solver.marginal_covariance(ba.poses[4], &cov));
    CHECK_MATRIX_CLOSE(cov, Sigma.block(12, 12, 6, 6), 1e-8);
    REQUIRE(solver.marginal_covariance(ba.points[7], &cov));
    CHECK_MATRIX_CLOSE(cov, Sigma.block(24 + 21, 24 + 21, 3, 3), 1e-8);
    CHECK_FALSE(solver.marginal_covariance(ba.poses[0], &cov));  // constant
  }
}

TEST_CASE("Robust loss: LM with Huber or Cauchy resists an outlier", "[solver][loss]") {
  auto run = [](std::shared_ptr<const Loss> loss) {
    auto ba = make_synthetic_ba(6, 60, 0.01, 0.02, 21);
    ba.values.set_se3(ba.poses[0], ba.true_poses[0]);
    ba.values.set_se3(ba.poses[1], ba.true_poses[1]);
    ba.values.set_constant(ba.poses[0]);
    ba.values.set_constant(ba.poses[1]);
    // Rebuild the factors with the loss, and corrupt 5 observations by 40 px.
    Problem pb;
    for (VarId p : ba.points) pb.set_eliminate(p);
    int k = 0;
    for (const auto& f : ba.problem.factors()) {
      const auto* pf = dynamic_cast<const test::PinholeSe3Factor*>(f.factor.get());
      REQUIRE(pf);
      std::shared_ptr<const Factor> use = f.factor;
      if (k++ % 50 == 7) {
        // Observation of the true projection shifted by 40 px: rebuild from the truth.
        const SE3& T = ba.true_poses[static_cast<std::size_t>(f.vars[0])];
        const Vec3 pc = T.inverse() * ba.true_points[static_cast<std::size_t>(f.vars[1] - 6)];
        use = std::make_shared<test::PinholeSe3Factor>(400.0 * Vec2(pc.x() / pc.z(), pc.y() / pc.z()) + Vec2(360, 240), 400.0,
                                                       Vec2(320, 240));
      }
      pb.add_factor(use, f.vars, {}, loss);
    }
    SolverOptions opt;
    opt.max_iterations = 100;
    Solver(pb, ba.values, opt).solve();
    double err = 0.0;
    for (std::size_t i = 2; i < ba.poses.size(); ++i) err = std::max(err, ba.values.se3(ba.poses[i]).minus(ba.true_poses[i]).norm());
    return err;
  };
  const double plain = run(nullptr);
  const double huber = run(std::make_shared<HuberLoss>(1.0));
  const double cauchy = run(std::make_shared<CauchyLoss>(1.0));
  INFO("max pose error: plain " << plain << ", huber " << huber << ", cauchy " << cauchy);
  CHECK(huber < 0.3 * plain);
  CHECK(cauchy < 0.1 * plain);
}

TEST_CASE("Robust losses: rho derivatives match numeric differentiation", "[solver][loss]") {
  const HuberLoss h(1.3);
  const CauchyLoss c(0.7);
  const TukeyLoss t(2.0);
  for (const Loss* l : std::vector<const Loss*>{&h, &c, &t}) {
    for (double s : {0.01, 0.5, 1.0, 1.5, 3.9, 10.0}) {
      double r[3], rp[3], rm[3];
      const double e = 1e-6;
      l->evaluate(s, r);
      l->evaluate(s + e, rp);
      l->evaluate(s - e, rm);
      CHECK(r[1] == Approx((rp[0] - rm[0]) / (2 * e)).epsilon(1e-5).margin(1e-9));
      CHECK(r[2] == Approx((rp[1] - rm[1]) / (2 * e)).epsilon(1e-4).margin(1e-7));
    }
  }
}

TEST_CASE("Two threads give the same iterates as one", "[solver][threads]") {
  std::vector<double> final_cost;
  std::vector<std::vector<double>> final_values;
  for (int threads : {1, 2}) {
    auto ba = make_synthetic_ba(10, 400, 0.02, 0.05, 8);
    ba.values.set_constant(ba.poses[0]);
    SolverOptions opt;
    opt.num_threads = threads;
    opt.max_iterations = 5;
    opt.function_tolerance = opt.gradient_tolerance = opt.parameter_tolerance = 0.0;
    const SolverSummary s = Solver(ba.problem, ba.values, opt).solve();
    CHECK(s.iterations == 5);
    final_cost.push_back(s.final_cost);
    final_values.push_back(ba.values.raw());
  }
  CHECK(final_cost[1] == Approx(final_cost[0]).epsilon(1e-9).margin(1e-10));
  double diff = 0.0;
  for (std::size_t i = 0; i < final_values[0].size(); ++i) diff = std::max(diff, std::abs(final_values[0][i] - final_values[1][i]));
  CHECK(diff < 1e-9);
}

TEST_CASE("Solver options validate themselves", "[solver]") {
  SolverOptions o;
  std::string why;
  CHECK(o.is_valid(&why));
  o.num_threads = 0;
  CHECK_FALSE(o.is_valid(&why));
  CHECK_THAT(why, Catch::Contains("num_threads"));
  o = {};
  o.min_relative_decrease = 1.5;
  CHECK_FALSE(o.is_valid(&why));
}

TEST_CASE("Automatic linear solver: dense when small or filled, CHOLMOD when sparse", "[solver][linear]") {
  // 70 poses along a line, each point seen by 3 consecutive poses: a banded reduced system.
  Values values;
  Problem problem;
  std::vector<VarId> poses;
  for (int i = 0; i < 70; ++i) poses.push_back(values.add_se3(SE3(SO3(), Vec3(0.3 * i, 0, 0))));
  values.set_constant(poses[0]);
  for (int i = 0; i + 3 <= 70; ++i) {
    for (int k = 0; k < 6; ++k) {
      const Vec3 X(0.3 * i + 0.3 + 0.1 * k, 0.2 * (k % 3) - 0.2, 4.0 + 0.1 * k);
      const VarId x = values.add_vector(X);
      problem.set_eliminate(x);
      for (int o = 0; o < 3; ++o) {
        const Vec3 p = X - Vec3(0.3 * (i + o), 0, 0);
        problem.add_factor(std::make_shared<test::PinholeSe3Factor>(400.0 * Vec2(p.x() / p.z(), p.y() / p.z()) + Vec2(320, 240), 400.0,
                                                                    Vec2(320, 240)),
                           {poses[static_cast<std::size_t>(i + o)], x});
      }
    }
  }
  SolverOptions opt;
  LinearSystem banded(problem, values, opt);
  CHECK(banded.reduced_dim() == 69 * 6);
  CHECK(banded.sparse_flop_ratio() < opt.dense_flop_ratio);
  CHECK(banded.backend() == LinearSolverType::kCholmod);
  // A dense (all-see-all) problem of the same order is factorized densely.
  auto ba = make_synthetic_ba(70, 30, 0.0, 0.0, 1);
  LinearSystem filled(ba.problem, ba.values, opt);
  CHECK(filled.sparse_flop_ratio() >= opt.dense_flop_ratio);
  CHECK(filled.backend() == LinearSolverType::kDense);
  // And a small one without any analysis.
  auto small = make_synthetic_ba(6, 30, 0.0, 0.0, 1);
  LinearSystem tiny(small.problem, small.values, opt);
  CHECK(tiny.backend() == LinearSolverType::kDense);
}

TEST_CASE("Covariance after fixing the gauge rebuilds the structure", "[solver][covariance]") {
  auto ba = gauge_fixed_problem(6);
  ba.values.set_constant(ba.poses[0], false);
  ba.values.set_constant(ba.poses[1], false);
  Solver solver(ba.problem, ba.values, {});
  solver.solve();
  Eigen::MatrixXd cov;
  // The pose priors pin one pose; the gauge is otherwise free: singular without fixing.
  ba.values.set_constant(ba.poses[0]);
  ba.values.set_constant(ba.poses[1]);
  REQUIRE(solver.marginal_covariance(ba.poses[4], &cov));
  Eigen::MatrixXd J;
  Eigen::VectorXd r;
  dense_jacobian(ba.problem, ba.values, &J, &r);
  const Eigen::MatrixXd Sigma = (J.transpose() * J).inverse();
  CHECK_MATRIX_CLOSE(cov, Sigma.block(12, 12, 6, 6), 1e-8);
}

TEST_CASE("The test factors' analytic Jacobians match numeric differentiation", "[solver][jacobian]") {
  const SE3 T(SO3::exp(Vec3(0.2, -0.4, 0.9)), Vec3(0.3, -0.2, -1.0));
  const Vec3 X = T * Vec3(0.4, -0.3, 3.0);
  double pose[7];
  store_se3(T, pose);
  const test::PinholeSe3Factor f(Vec2(300, 200), 400.0, Vec2(320, 240));
  const double* params[2] = {pose, X.data()};
  Vec2 r;
  Eigen::Matrix<double, 2, 6, Eigen::RowMajor> J0;
  Eigen::Matrix<double, 2, 3, Eigen::RowMajor> J1;
  double* jac[2] = {J0.data(), J1.data()};
  REQUIRE(f.evaluate(params, r.data(), jac));
  const auto n0 = test::numeric_jacobian<2, 6>([&](const Vec6& d) {
    double p2[7];
    store_se3(T.plus(d), p2);
    const double* pp[2] = {p2, X.data()};
    Vec2 r2 = Vec2::Zero();
    REQUIRE(f.evaluate(pp, r2.data(), nullptr));
    return Vec2(r2 - r);
  });
  const auto n1 = test::numeric_jacobian<2, 3>([&](const Vec3& d) {
    const Vec3 X2 = X + d;
    const double* pp[2] = {pose, X2.data()};
    Vec2 r2 = Vec2::Zero();
    REQUIRE(f.evaluate(pp, r2.data(), nullptr));
    return Vec2(r2 - r);
  });
  CHECK_MATRIX_CLOSE(Eigen::MatrixXd(J0), Eigen::MatrixXd(n0), 1e-6);
  CHECK_MATRIX_CLOSE(Eigen::MatrixXd(J1), Eigen::MatrixXd(n1), 1e-6);

  const test::PosePriorFactor prior(SE3(SO3::exp(Vec3(0.1, 0.0, -0.2)), Vec3(1, 2, 3)));
  const double* pp[1] = {pose};
  Vec6 rp;
  Eigen::Matrix<double, 6, 6, Eigen::RowMajor> Jp;
  double* jp[1] = {Jp.data()};
  REQUIRE(prior.evaluate(pp, rp.data(), jp));
  const auto np = test::numeric_jacobian<6, 6>([&](const Vec6& d) {
    double p2[7];
    store_se3(T.plus(d), p2);
    const double* q[1] = {p2};
    Vec6 r2 = Vec6::Zero();
    REQUIRE(prior.evaluate(q, r2.data(), nullptr));
    return Vec6(r2 - rp);
  });
  CHECK_MATRIX_CLOSE(Eigen::MatrixXd(Jp), Eigen::MatrixXd(np), 1e-6);
}

TEST_CASE("Schur step with the rank-R kernel: any factor order, repeated observations", "[solver][schur]") {
  // BAL-style cameras (R^9) and points, observations in shuffled order, and some points observed twice
  // by the same camera: every orientation branch of the rank-R form against the dense solve.
  std::mt19937 g(13);
  std::normal_distribution<double> n(0.0, 1.0);
  Values values;
  Problem problem;
  std::vector<VarId> cams, pts;
  for (int c = 0; c < 12; ++c) {
    Eigen::Matrix<double, 9, 1> cam;
    cam << 0.05 * n(g), 0.05 * n(g), 0.05 * n(g), 0.25 * c, 0.1 * n(g), 0.1 * n(g), 500.0, -0.05, 0.01;
    cams.push_back(values.add_vector(cam));
  }
  std::vector<std::pair<int, int>> obs;
  for (int j = 0; j < 40; ++j) {
    pts.push_back(values.add_vector(Vec3(0.5 * n(g) + 1.2, 0.5 * n(g), -4.0 - std::abs(n(g)))));
    problem.set_eliminate(pts.back());
    // Every 5th point is seen by all 12 cameras and twice by one: many blocks, so the rank-R form is
    // still the cheaper one and its same-block branch runs.
    for (int c = 0; c < 12; ++c)
      if (j % 5 == 0 || (j + c) % 3 != 0) obs.emplace_back(c, j);
    if (j % 5 == 0) obs.emplace_back(j % 12, j);
  }
  std::shuffle(obs.begin(), obs.end(), g);
  for (const auto& [c, j] : obs) {
    problem.add_factor(std::make_shared<SnavelyFactor>(Eigen::Vector2d(20.0 * n(g), 20.0 * n(g))),
                       {cams[static_cast<std::size_t>(c)], pts[static_cast<std::size_t>(j)]});
  }
  for (double inv_radius : {1e-3, 1e-1}) {
    SolverOptions opt;
    LinearSystem sys(problem, values, opt);
    const auto [cost, model_change, delta] = linearize_and_step(sys, values, inv_radius);
    Eigen::MatrixXd J;
    Eigen::VectorXd r;
    dense_jacobian(problem, values, &J, &r);
    const Eigen::VectorXd ref = dense_step(J, r, inv_radius);
    CHECK((delta - ref).norm() <= 1e-9 * ref.norm());
  }
}

TEST_CASE("Stereo-like landmarks (the streamed kernel, the fixed-size linearization): steps equal the dense solve",
          "[solver][schur]") {
  // Every observation twice, as a stereo rig's two cameras see a point from one body pose: two
  // factors per (pose, point) block, so the W form and its streamed kernel run. Full 2x2 whitening,
  // Huber on some factors, a pose prior (a plain factor) and a point prior (a landmark with another
  // factor, which takes the general kernel), then new weights (the cached whitening must follow).
  auto ba = make_synthetic_ba(6, 40, 0.02, 0.05, 5);
  std::mt19937 g(7);
  std::normal_distribution<double> n(0.0, 1.0);
  const std::size_t mono = ba.problem.num_factors();
  std::vector<FactorId> ids;
  for (std::size_t fi = 0; fi < mono; ++fi) {
    const FactorEntry f = ba.problem.factor(static_cast<FactorId>(fi));
    Eigen::Matrix2d L;
    L << 1.0 + 0.3 * std::abs(n(g)), 0.0, 0.2 * n(g), 1.0 + 0.3 * std::abs(n(g));
    const auto loss = fi % 3 == 0 ? std::make_shared<HuberLoss>(0.5) : nullptr;
    ba.problem.set_sqrt_info(static_cast<FactorId>(fi), L);
    ids.push_back(static_cast<FactorId>(fi));
    ids.push_back(ba.problem.add_factor(f.factor, f.vars, L.transpose(), loss));
  }
  ba.problem.add_factor(std::make_shared<test::PointPriorFactor>(ba.true_points[7]), {ba.points[7]},
                        Eigen::MatrixXd::Identity(3, 3) * 2.0);
  ba.problem.add_factor(std::make_shared<test::PosePriorFactor>(ba.true_poses[0]), {ba.poses[0]},
                        Eigen::MatrixXd::Identity(6, 6) * 30.0);
  // Pull the observations off their noise-free values so that the Huber factors are outliers.
  for (VarId p : ba.points) Eigen::Map<Vec3>(ba.values.data(p)) += 0.2 * Vec3(n(g), n(g), n(g));
  for (int reweight = 0; reweight < 2; ++reweight) {
    if (reweight == 1) {
      for (FactorId id : ids) ba.problem.set_sqrt_info(id, Eigen::Matrix2d::Identity() * (1.0 + 0.5 * std::abs(n(g))));
    }
    for (double inv_radius : {0.0, 1e-3, 1e-1}) {
      CAPTURE(reweight, inv_radius);
      SolverOptions opt;
      LinearSystem sys(ba.problem, ba.values, opt);
      CHECK(sys.streamed_landmarks() > 30);
      CHECK(sys.streamed_landmarks() < sys.eliminated_blocks());  // the prior's point takes the general kernel
      const auto [cost, model_change, delta] = linearize_and_step(sys, ba.values, inv_radius);
      // The dense reference, with Huber applied as Triggs' correction does where rho'' <= 0 (all of
      // Huber): residual and Jacobian rows scaled by sqrt(rho').
      Eigen::MatrixXd J;
      Eigen::VectorXd r;
      dense_jacobian(ba.problem, ba.values, &J, &r);
      double robust = 0.0;
      int row = 0;
      for (const auto& f : ba.problem.factors()) {
        const int rd = f.factor->residual_dim();
        const double sq = r.segment(row, rd).squaredNorm();
        if (f.loss) {
          double rho[3];
          f.loss->evaluate(sq, rho);
          robust += 0.5 * rho[0];
          // Huber outliers (rho'' = 0): residual and Jacobian scaled by sqrt(rho').
          r.segment(row, rd) *= std::sqrt(rho[1]);
          J.middleRows(row, rd) *= std::sqrt(rho[1]);
        } else {
          robust += 0.5 * sq;
        }
        row += rd;
      }
      CHECK(cost == Approx(robust).epsilon(1e-12));
      const Eigen::VectorXd ref = dense_step(J, r, inv_radius);
      REQUIRE(delta.size() == ref.size());
      CHECK((delta - ref).norm() <= 1e-8 * ref.norm());
      CHECK(model_change == Approx(0.5 * r.squaredNorm() - 0.5 * (r + J * delta).squaredNorm()).epsilon(1e-8));
    }
  }
}

TEST_CASE("Batch marginal covariances equal the single ones", "[solver][covariance]") {
  auto ba = gauge_fixed_problem(4);
  Solver solver(ba.problem, ba.values, {});
  solver.solve();
  std::vector<VarId> vars = {ba.poses[2], ba.points[0], ba.points[7], ba.poses[5]};
  std::vector<Eigen::MatrixXd> covs;
  REQUIRE(solver.marginal_covariances(vars, &covs));
  for (std::size_t k = 0; k < vars.size(); ++k) {
    Eigen::MatrixXd c;
    REQUIRE(solver.marginal_covariance(vars[k], &c));
    CHECK_MATRIX_CLOSE(covs[k], c, 1e-12);
  }
  vars.push_back(ba.poses[0]);  // constant: no covariance, the others still delivered
  CHECK_FALSE(solver.marginal_covariances(vars, &covs));
  CHECK(covs[1].rows() == 3);
  CHECK(covs.back().size() == 0);
}

namespace {

/// r = sum_i A_i x_i - c over any number of R^3 variables (a stand-in for a marginal prior over a
/// whole window: pose, velocity and bias of every keyframe).
class LinearSumFactor final : public Factor {
 public:
  LinearSumFactor(std::vector<Eigen::Matrix<double, 6, 3>> A, const Vec6& c) : A_(std::move(A)), c_(c) {}
  int residual_dim() const override { return 6; }
  int num_variables() const override { return static_cast<int>(A_.size()); }
  int tangent_dim(int) const override { return 3; }
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override {
    Eigen::Map<Vec6> r(residual);
    r = -c_;
    for (std::size_t i = 0; i < A_.size(); ++i) {
      r += A_[i] * Eigen::Map<const Vec3>(params[i]);
      if (jacobians && jacobians[i]) {
        Eigen::Map<Eigen::Matrix<double, 6, 3, Eigen::RowMajor>> J(jacobians[i]);
        J = A_[i];
      }
    }
    return true;
  }

 private:
  std::vector<Eigen::Matrix<double, 6, 3>> A_;
  Vec6 c_;
};

/// rho(s) = s + c s^2 / 2: rho'' = c > 0 everywhere, the case where Triggs' correction has its
/// curvature term (Huber, Cauchy and Tukey all have rho'' <= 0).
class QuarticLoss final : public Loss {
 public:
  explicit QuarticLoss(double c) : c_(c) {}
  void evaluate(double s, double rho[3]) const override {
    rho[0] = s + 0.5 * c_ * s * s;
    rho[1] = 1.0 + c_ * s;
    rho[2] = c_;
  }

 private:
  double c_;
};

/// The Schur step of a LinearSystem against the dense solve.
void check_step_against_dense(const Problem& problem, const Values& values, double inv_radius) {
  LinearSystem sys(problem, values, {});
  const auto [cost, model_change, delta] = linearize_and_step(sys, values, inv_radius);
  Eigen::MatrixXd J;
  Eigen::VectorXd r;
  dense_jacobian(problem, values, &J, &r);
  const Eigen::VectorXd ref = dense_step(J, r, inv_radius);
  CHECK((delta - ref).norm() <= 1e-9 * ref.norm());
}

/// Final values of a fresh problem built from the active factors of pb (same ids for variables).
std::vector<double> fresh_solution(const Problem& pb, Values v) {
  Problem fresh;
  for (VarId i = 0; i < v.size(); ++i)
    if (pb.eliminate(i)) fresh.set_eliminate(i);
  for (const auto& f : pb.factors())
    if (f.active()) fresh.add_factor(f.factor, f.vars, f.sqrt_info, f.loss);
  Solver(fresh, v, {}).solve();
  return v.raw();
}

}  // namespace

TEST_CASE("A factor over 40 variables: the Schur step equals the dense solve", "[solver][schur]") {
  auto ba = gauge_fixed_problem(8);
  std::mt19937 g(3);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<VarId> vars;
  std::vector<Eigen::Matrix<double, 6, 3>> A;
  for (int i = 0; i < 40; ++i) {
    vars.push_back(ba.values.add_vector(Vec3(n(g), n(g), n(g))));
    A.push_back(Eigen::Matrix<double, 6, 3>::NullaryExpr([&] { return n(g); }));
  }
  // Each new variable also gets a weak prior of its own, so that the system is positive definite.
  for (VarId v : vars) ba.problem.add_factor(std::make_shared<test::PointPriorFactor>(Vec3::Zero()), {v});
  ba.problem.add_factor(std::make_shared<LinearSumFactor>(A, Vec6::Ones()), vars, 10.0 * Eigen::MatrixXd::Identity(6, 6));
  for (double inv_radius : {0.0, 1e-2}) check_step_against_dense(ba.problem, ba.values, inv_radius);
  const SolverSummary s = Solver(ba.problem, ba.values, {}).solve();
  INFO(s.brief());
  CHECK(s.termination == Termination::kConvergence);
}

TEST_CASE("Editing a problem between solves equals solving the edited problem afresh", "[solver][edit]") {
  auto ba = gauge_fixed_problem(6);
  Solver solver(ba.problem, ba.values, {});
  REQUIRE(solver.solve().usable());
  const std::uint64_t version = ba.problem.structure_version();
  // Re-weight: the structure version stays, the solution moves.
  ba.problem.set_sqrt_info(3, 4.0 * Eigen::MatrixXd::Identity(2, 2));
  CHECK(ba.problem.structure_version() == version);
  // Remove observations and a whole point (its factors first), perturb, and solve with the same
  // Solver: the same values as a new problem without them.
  std::vector<FactorId> of_point;
  for (FactorId f = 0; f < static_cast<FactorId>(ba.problem.num_factors()); ++f) {
    const auto& e = ba.problem.factors()[static_cast<std::size_t>(f)];
    if (e.active() && e.vars.size() == 2 && e.vars[1] == ba.points[11]) of_point.push_back(f);
  }
  REQUIRE(of_point.size() >= 2);
  for (FactorId f : of_point) ba.problem.remove_factor(f);
  ba.values.remove(ba.points[11]);
  ba.problem.remove_factor(0);
  ba.problem.remove_factor(7);
  CHECK(ba.problem.structure_version() != version);
  CHECK(ba.problem.num_active() == ba.problem.num_factors() - of_point.size() - 2);
  for (VarId p : {ba.points[2], ba.points[20]}) ba.values.vector(p) += Vec3(0.05, -0.03, 0.02);
  const std::vector<double> expected = fresh_solution(ba.problem, ba.values);
  const SolverSummary s = solver.solve();
  INFO(s.brief());
  REQUIRE(s.usable());
  const std::vector<double>& got = ba.values.raw();
  double worst = 0.0;
  for (std::size_t i = 0; i < got.size(); ++i) worst = std::max(worst, std::abs(got[i] - expected[i]));
  CHECK(worst < 1e-9);
  // A new point recycles the removed id and the removed factor ids; the Schur step is still exact.
  const VarId p = ba.values.add_vector(ba.true_points[11]);
  CHECK(p == ba.points[11]);
  CHECK(ba.values.num_live() == ba.values.size());
  ba.problem.set_eliminate(p);
  const auto obs = ba.problem.factors()[static_cast<std::size_t>(of_point[0])];
  CHECK_FALSE(obs.active());
  const FactorId reused = ba.problem.add_factor(std::make_shared<test::PointPriorFactor>(ba.true_points[11]), {p});
  CHECK(reused == 7);  // the last id freed is the first reused
  check_step_against_dense(ba.problem, ba.values, 1e-3);
}

TEST_CASE("A degenerate landmark is left out of the covariances, and the rest still match the dense inverse", "[solver][covariance]") {
  auto ba = gauge_fixed_problem(5);
  // A point seen once (its 3x3 block has rank 2).
  const VarId lone = ba.values.add_vector(Vec3(0.3, -0.2, 0.1));
  ba.problem.set_eliminate(lone);
  const Vec3 p = ba.true_poses[3].inverse() * Vec3(0.3, -0.2, 0.1);
  ba.problem.add_factor(std::make_shared<test::PinholeSe3Factor>(Vec2(400 * p.x() / p.z() + 320, 400 * p.y() / p.z() + 240), 400.0,
                                                                 Vec2(320, 240)),
                        {ba.poses[3], lone});
  Solver solver(ba.problem, ba.values, {});
  std::vector<Eigen::MatrixXd> covs;
  CHECK_FALSE(solver.marginal_covariances({ba.poses[4], ba.points[6], lone}, &covs));
  CHECK(solver.degenerate_landmarks() == 1);
  CHECK(covs[2].size() == 0);
  REQUIRE(covs[0].rows() == 6);
  REQUIRE(covs[1].rows() == 3);
  // Reference: the dense inverse without the lone point's observation.
  Problem without;
  for (VarId i = 0; i < ba.values.size(); ++i)
    if (ba.problem.eliminate(i)) without.set_eliminate(i);
  for (const auto& f : ba.problem.factors())
    if (f.vars.back() != lone) without.add_factor(f.factor, f.vars, f.sqrt_info, f.loss);
  ba.values.set_constant(lone);
  Eigen::MatrixXd J;
  Eigen::VectorXd r;
  dense_jacobian(without, ba.values, &J, &r);
  const Eigen::MatrixXd Sigma = (J.transpose() * J).inverse();
  CHECK_MATRIX_CLOSE(covs[0], Sigma.block(12, 12, 6, 6), 1e-8);
  CHECK_MATRIX_CLOSE(covs[1], Sigma.block(24 + 18, 24 + 18, 3, 3), 1e-8);
}

TEST_CASE("Joint covariance of two poses and the reduced normal equations equal the dense ones", "[solver][covariance]") {
  for (LinearSolverType backend : {LinearSolverType::kDense, LinearSolverType::kCholmod}) {
    CAPTURE(to_string(backend));
    auto ba = gauge_fixed_problem(9);
    SolverOptions opt;
    opt.linear_solver = backend;
    Solver solver(ba.problem, ba.values, opt);
    solver.solve();
    Eigen::MatrixXd J;
    Eigen::VectorXd r;
    dense_jacobian(ba.problem, ba.values, &J, &r);
    const Eigen::MatrixXd H = J.transpose() * J;
    const Eigen::MatrixXd Sigma = H.inverse();
    Eigen::MatrixXd cov;
    REQUIRE(solver.joint_marginal_covariance({ba.poses[5], ba.poses[2]}, &cov));
    Eigen::MatrixXd ref(12, 12);
    ref << Sigma.block(18, 18, 6, 6), Sigma.block(18, 0, 6, 6), Sigma.block(0, 18, 6, 6), Sigma.block(0, 0, 6, 6);
    CHECK_MATRIX_CLOSE(cov, ref, 1e-8);
    CHECK_FALSE(solver.joint_marginal_covariance({ba.poses[2], ba.points[0]}, &cov));  // a landmark is not reduced
    // Schur complement of the points out of the dense H: poses 2..5 are the 24 reduced columns.
    std::vector<VarId> order;
    Eigen::MatrixXd S;
    Eigen::VectorXd b;
    REQUIRE(solver.reduced_normal_equations(&order, &S, &b));
    CHECK(order == std::vector<VarId>({ba.poses[2], ba.poses[3], ba.poses[4], ba.poses[5]}));
    const int nr = 24, ne = static_cast<int>(H.rows()) - nr;
    const Eigen::MatrixXd Hll_inv = H.bottomRightCorner(ne, ne).inverse();
    const Eigen::MatrixXd S_ref = H.topLeftCorner(nr, nr) - H.topRightCorner(nr, ne) * Hll_inv * H.bottomLeftCorner(ne, nr);
    const Eigen::VectorXd g = J.transpose() * r;
    const Eigen::VectorXd b_ref = g.head(nr) - H.topRightCorner(nr, ne) * Hll_inv * g.tail(ne);
    CHECK_MATRIX_CLOSE(S, S_ref, 1e-9);
    CHECK_MATRIX_CLOSE(b, b_ref, 1e-9);
  }
}

TEST_CASE("Robust loss with rho'' > 0: the corrected system is the Newton step of the robust cost", "[solver][loss]") {
  // One factor r = A x - c, x in R^3, under rho(s) = s + c s^2 / 2. Triggs' correction makes the
  // Gauss-Newton model's Hessian J' (rho' I + 2 rho'' r r') J and its gradient rho' J' r: the step is
  // -H^-1 g. Without the curvature term the step would be the plain least-squares one, -(A'A)^-1 A' r.
  Eigen::Matrix<double, 6, 3> A;
  A << 1.0, 0.2, -0.3, 0.1, 0.9, 0.4, -0.2, 0.3, 1.1, 0.5, -0.1, 0.2, 0.0, 0.6, -0.4, 0.3, 0.2, 0.8;
  Vec6 c;
  c << 0.4, -0.7, 1.2, 0.3, -0.5, 0.9;
  const Vec3 x0(0.2, -0.1, 0.3);
  Values values;
  const VarId x = values.add_vector(x0);
  Problem problem;
  const double k = 0.8;
  problem.add_factor(std::make_shared<LinearSumFactor>(std::vector<Eigen::Matrix<double, 6, 3>>{A}, c), {x}, {},
                     std::make_shared<QuarticLoss>(k));
  SolverOptions opt;
  opt.jacobi_scaling = false;
  LinearSystem sys(problem, values, opt);
  const auto [cost, model_change, delta] = linearize_and_step(sys, values, 1e-14);
  const Vec6 r = A * x0 - c;
  const double sq = r.squaredNorm();
  const Eigen::Matrix3d H = A.transpose() * ((1.0 + k * sq) * Eigen::Matrix<double, 6, 6>::Identity() + 2.0 * k * r * r.transpose()) * A;
  const Vec3 g = (1.0 + k * sq) * A.transpose() * r;
  const Vec3 newton = -H.ldlt().solve(g);
  const Vec3 plain = -(A.transpose() * A).ldlt().solve(A.transpose() * r);
  INFO("step " << delta.transpose() << ", Newton " << newton.transpose() << ", plain least squares " << plain.transpose());
  REQUIRE(delta.size() == 3);
  CHECK((delta - newton).norm() < 1e-8 * newton.norm());
  CHECK((newton - plain).norm() > 0.05 * newton.norm());  // the two differ: the check can tell them apart
  CHECK(cost == Approx(0.5 * (sq + 0.5 * k * sq * sq)));
}

namespace {
/// r = A x_a + B x_p - c: a linear factor of any residual size over a 6-dimensional variable and a
/// landmark of any size, for the Schur kernels no BA factor reaches.
class LinearPairFactor final : public Factor {
 public:
  LinearPairFactor(Eigen::MatrixXd A, Eigen::MatrixXd B, Eigen::VectorXd c) : A_(std::move(A)), B_(std::move(B)), c_(std::move(c)) {}
  int residual_dim() const override { return static_cast<int>(c_.size()); }
  int num_variables() const override { return 2; }
  int tangent_dim(int i) const override { return static_cast<int>(i == 0 ? A_.cols() : B_.cols()); }
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override {
    Eigen::Map<Eigen::VectorXd> r(residual, c_.size());
    r = A_ * Eigen::Map<const Eigen::VectorXd>(params[0], A_.cols()) + B_ * Eigen::Map<const Eigen::VectorXd>(params[1], B_.cols()) - c_;
    using RowMap = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
    if (jacobians && jacobians[0]) RowMap(jacobians[0], A_.rows(), A_.cols()) = A_;
    if (jacobians && jacobians[1]) RowMap(jacobians[1], B_.rows(), B_.cols()) = B_;
    return true;
  }

 private:
  Eigen::MatrixXd A_, B_;
  Eigen::VectorXd c_;
};
}  // namespace

TEST_CASE("Schur kernels for 4-dimensional residuals and 1-dimensional landmarks agree with the dense solve", "[solver][linear]") {
  // The specialized kernels kR4P3A6 (residual 4, landmark 3) and kR2P1A6 (residual 2, landmark 1),
  // and the generic one (residual 3), each on 5 six-dimensional variables and 40 landmarks seen by 3.
  for (const auto& [rdim, pdim] : std::vector<std::pair<int, int>>{{4, 3}, {2, 1}, {3, 2}}) {
    std::mt19937 rng(static_cast<unsigned>(10 * rdim + pdim));
    std::normal_distribution<double> n(0.0, 1.0);
    auto random = [&](int r, int c) {
      Eigen::MatrixXd m(r, c);
      for (int i = 0; i < r; ++i)
        for (int j = 0; j < c; ++j) m(i, j) = n(rng);
      return m;
    };
    Values values;
    Problem problem;
    std::vector<VarId> a;
    for (int i = 0; i < 5; ++i) a.push_back(values.add_vector(Eigen::VectorXd(random(6, 1))));
    for (int j = 0; j < 40; ++j) {
      const VarId x = values.add_vector(Eigen::VectorXd(random(pdim, 1)));
      problem.set_eliminate(x);
      for (int k = 0; k < 3; ++k)
        problem.add_factor(std::make_shared<LinearPairFactor>(random(rdim, 6), random(rdim, pdim), Eigen::VectorXd(random(rdim, 1))),
                           {a[static_cast<std::size_t>((j + k) % 5)], x});
    }
    INFO("residual " << rdim << ", landmark " << pdim);
    check_step_against_dense(problem, values, 1e-3);
    check_step_against_dense(problem, values, 1e-9);
  }
}

TEST_CASE("The residuals a solve hands out equal the factors evaluated at its final values", "[solver][residuals]") {
  auto ba = gauge_fixed_problem(9);
  const auto huber = std::make_shared<HuberLoss>(0.5);
  for (FactorId f = 2; f < 40; f += 3) ba.problem.set_loss(f, huber);  // a loss scales the whitened residual; the raw one must not be
  ba.problem.set_sqrt_info(4, Eigen::Matrix2d{{2.0, 0.0}, {0.7, 1.5}});
  Solver solver(ba.problem, ba.values, {});
  CHECK_FALSE(solver.linearized_residual(0));  // nothing linearized yet

  auto check_all = [&](const char* when) {
    INFO(when);
    int checked = 0;
    double worst = 0.0;
    for (FactorId f = 0; f < static_cast<FactorId>(ba.problem.num_factors()); ++f) {
      const FactorEntry& e = ba.problem.factors()[static_cast<std::size_t>(f)];
      if (!e.active()) continue;
      const LinearizedResidual lr = solver.linearized_residual(f);
      REQUIRE(lr);
      const int rd = e.factor->residual_dim();
      REQUIRE(lr.dim == rd);
      std::vector<const double*> params;
      const Values& read_only = ba.values;  // a write access would invalidate what the solver hands out
      for (VarId v : e.vars) params.push_back(read_only.data(v));
      Eigen::VectorXd r(rd);
      REQUIRE(e.factor->evaluate(params.data(), r.data(), nullptr));
      const Eigen::MatrixXd L = e.sqrt_info.size() ? e.sqrt_info : Eigen::MatrixXd::Identity(rd, rd);
      const Eigen::Map<const Eigen::VectorXd> got(lr.r, rd);
      worst = std::max(worst, (got - r).norm() / (1.0 + r.norm()));
      worst = std::max(worst, std::abs(lr.squared_norm - (L * r).squaredNorm()) / (1.0 + (L * r).squaredNorm()));
      ++checked;
    }
    CHECK(checked == static_cast<int>(ba.problem.num_active()));
    CHECK(worst < 1e-12);
  };

  // Ended by the parameter tolerance, then (looser) by the function tolerance: both discard the last
  // candidate, the values are back at the last linearized point.
  SolverSummary s = solver.solve();
  REQUIRE(s.message == "parameter tolerance reached");
  check_all("converged (parameter tolerance)");
  for (VarId p : {ba.points[4], ba.points[9]}) ba.values.vector(p) += Vec3(0.2, 0.1, -0.1);
  SolverOptions loose;
  loose.function_tolerance = 1e-2;
  loose.parameter_tolerance = 0.0;
  solver.set_options(loose);
  s = solver.solve();
  REQUIRE(s.message == "function tolerance reached");
  check_all("converged (function tolerance)");
  solver.set_options({});
  // Values written since (a caller restoring an earlier state): nothing handed out.
  const std::vector<double> solved = ba.values.raw();
  ba.values.set_raw(solved);
  CHECK_FALSE(solver.linearized_residual(0));
  ba.values.vector(ba.points[2]);  // write access, even without a write
  CHECK_FALSE(solver.linearized_residual(0));
  REQUIRE(solver.solve().usable());
  check_all("solved again");
  // A variable made constant changes the structure.
  ba.values.set_constant(ba.points[7]);
  CHECK_FALSE(solver.linearized_residual(0));
  ba.values.set_constant(ba.points[7], false);
  REQUIRE(solver.solve().usable());
  // Ended by the iteration limit, from a perturbed start (steps accepted and rejected).
  for (VarId p : {ba.points[3], ba.points[8]}) ba.values.vector(p) += Vec3(0.3, -0.2, 0.1);
  SolverOptions o;
  o.max_iterations = 2;
  o.initial_trust_region_radius = 1e-2;  // small: the first steps are short
  solver.set_options(o);
  s = solver.solve();
  REQUIRE(s.termination == Termination::kNoConvergence);
  check_all("iteration limit");

  // A covariance call linearizes again, at the same values: still valid.
  Eigen::MatrixXd cov;
  REQUIRE(solver.marginal_covariance(ba.points[0], &cov));
  check_all("after a covariance");

  // New weights or a new structure: nothing is handed out until the next linearization.
  ba.problem.set_sqrt_info(4, Eigen::Matrix2d::Identity());
  CHECK_FALSE(solver.linearized_residual(4));
  CHECK_FALSE(solver.linearized_residual(5));
  solver.set_options({});
  REQUIRE(solver.solve().usable());
  check_all("re-weighted and solved");
  ba.problem.remove_factor(6);
  CHECK_FALSE(solver.linearized_residual(5));
  REQUIRE(solver.solve().usable());
  CHECK_FALSE(solver.linearized_residual(6));
  check_all("edited and solved");
}
