#include "bench/bal_runs.hpp"
#include "bench/run_common.hpp"

#include <ceres/ceres.h>
#include <ceres/rotation.h>

#include <chrono>
#include <random>

#include "sulvio/factors/snavely.hpp"
#include "sulvio/solver/solver.hpp"

namespace sulvio::tools {
namespace {

/// The Snavely model as a Ceres autodiff functor (camera: angle-axis, t, f, k1, k2; point: X).
struct SnavelyAutodiff {
  explicit SnavelyAutodiff(const Eigen::Vector2d& uv) : u(uv.x()), v(uv.y()) {}
  template <typename T>
  bool operator()(const T* const cam, const T* const X, T* r) const {
    T P[3];
    ceres::AngleAxisRotatePoint(cam, X, P);
    for (int i = 0; i < 3; ++i) P[i] += cam[3 + i];
    const T px = -P[0] / P[2];
    const T py = -P[1] / P[2];
    const T r2 = px * px + py * py;
    const T d = T(1.0) + r2 * (cam[7] + cam[8] * r2);
    r[0] = cam[6] * d * px - T(u);
    r[1] = cam[6] * d * py - T(v);
    return true;
  }
  double u, v;
};

/// sulvio's analytic Snavely factor inside Ceres (same row-major Jacobian layout).
class SnavelyAnalytic final : public ceres::SizedCostFunction<2, 9, 3> {
 public:
  explicit SnavelyAnalytic(const Eigen::Vector2d& uv) : f_(uv) {}
  bool Evaluate(const double* const* params, double* residuals, double** jacobians) const override {
    return f_.evaluate(params, residuals, jacobians);
  }

 private:
  SnavelyFactor f_;
};

}  // namespace

BalRun run_sulvio(const BalProblem& bal, const BalRunOptions& o) {
  BalProblem p = bal;  // every solver starts from the same copy
  solver::Values values;
  solver::Problem problem;
  for (int c = 0; c < p.num_cameras; ++c) values.add_vector(p.camera(c), 9);
  for (int j = 0; j < p.num_points; ++j) problem.set_eliminate(values.add_vector(p.point(j), 3));
  std::shared_ptr<const solver::Loss> loss;
  if (o.loss == "huber") loss = std::make_shared<solver::HuberLoss>(o.loss_scale);
  if (o.loss == "cauchy") loss = std::make_shared<solver::CauchyLoss>(o.loss_scale);
  for (const auto& ob : p.observations) {
    problem.add_factor(std::make_shared<SnavelyFactor>(ob.uv), {ob.camera, p.num_cameras + ob.point}, {}, loss);
  }
  return sulvio_run(solver::Solver(problem, values, sulvio_options(o)).solve(), o.threads);
}

solver::SolverOptions sulvio_options(const BalRunOptions& o) {
  solver::SolverOptions opt;
  opt.num_threads = o.threads;
  opt.linear_solver = o.linear_solver == "dense"     ? solver::LinearSolverType::kDense
                      : o.linear_solver == "cholmod" ? solver::LinearSolverType::kCholmod
                                                     : solver::LinearSolverType::kAuto;
  if (o.iterations > 0) {
    opt.max_iterations = o.iterations;
    opt.function_tolerance = opt.gradient_tolerance = opt.parameter_tolerance = 0.0;
  } else {
    opt.max_iterations = o.max_iterations;
  }
  return opt;
}

BalRun sulvio_run(const solver::SolverSummary& s, int threads) {
  BalRun r;
  r.solver = "sulvio";
  r.threads = threads;
  r.iterations = s.iterations;
  r.successful = s.successful_steps;
  r.initial_cost = s.initial_cost;
  r.final_cost = s.final_cost;
  r.total_s = s.times.total_s;
  r.per_iteration_s = s.iterations > 0 ? (s.times.total_s - s.times.setup_s) / s.iterations : 0.0;
  r.termination = solver::to_string(s.termination) + " (" + solver::to_string(s.linear_solver_used) + ")";
  r.reduced_dim = s.reduced_dim;
  r.sparse_flop_ratio = s.sparse_flop_ratio;
  r.phases = {{"setup", s.times.setup_s},         {"linearize", s.times.linearize_s},
              {"schur", s.times.schur_s},         {"factorize", s.times.factorize_s}, {"backsub", s.times.backsub_s},
              {"update", s.times.update_s}};
  return r;
}

void set_ceres_options(const BalRunOptions& o, ceres::ParameterBlockOrdering* ordering, ceres::Solver::Options* opt) {
  opt->linear_solver_type = ceres::SPARSE_SCHUR;
  opt->sparse_linear_algebra_library_type = ceres::SUITE_SPARSE;
  opt->trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  opt->jacobi_scaling = true;
  opt->num_threads = o.threads;
  opt->minimizer_progress_to_stdout = false;
  opt->logging_type = ceres::SILENT;
  opt->linear_solver_ordering.reset(ordering);
  if (o.iterations > 0) {
    opt->max_num_iterations = o.iterations;
    opt->function_tolerance = opt->gradient_tolerance = opt->parameter_tolerance = 0.0;
  } else {
    opt->max_num_iterations = o.max_iterations;
  }
}

BalRun ceres_run(const ceres::Solver::Summary& s, const std::string& name, int threads) {
  BalRun r;
  r.solver = name;
  r.threads = threads;
  // Ceres lists iteration 0 (the initial evaluation) as a successful step; count linear solves only.
  r.iterations = static_cast<int>(s.iterations.size()) - 1;
  r.successful = s.num_successful_steps - 1;
  r.initial_cost = s.initial_cost;
  r.final_cost = s.final_cost;
  r.total_s = s.total_time_in_seconds;
  r.per_iteration_s = r.iterations > 0 ? s.minimizer_time_in_seconds / r.iterations : 0.0;
  r.termination = ceres::TerminationTypeToString(s.termination_type);
  r.phases = {{"preprocessor", s.preprocessor_time_in_seconds},
              {"minimizer", s.minimizer_time_in_seconds},
              {"residual", s.residual_evaluation_time_in_seconds},
              {"jacobian", s.jacobian_evaluation_time_in_seconds},
              {"linear_solver", s.linear_solver_time_in_seconds},
              {"postprocessor", s.postprocessor_time_in_seconds}};
  return r;
}

BalRun run_ceres(const BalProblem& bal, const BalRunOptions& o, bool analytic) {
  BalProblem p = bal;
  ceres::Problem::Options popt;
  ceres::Problem problem(popt);
  for (const auto& ob : p.observations) {
    ceres::CostFunction* cf =
        analytic ? static_cast<ceres::CostFunction*>(new SnavelyAnalytic(ob.uv))
                 : new ceres::AutoDiffCostFunction<SnavelyAutodiff, 2, 9, 3>(new SnavelyAutodiff(ob.uv));
    ceres::LossFunction* loss = nullptr;  // owned by the problem
    if (o.loss == "huber") loss = new ceres::HuberLoss(o.loss_scale);
    if (o.loss == "cauchy") loss = new ceres::CauchyLoss(o.loss_scale);
    problem.AddResidualBlock(cf, loss, p.camera(ob.camera), p.point(ob.point));
  }
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (int j = 0; j < p.num_points; ++j) ordering->AddElementToGroup(p.point(j), 0);
  for (int c = 0; c < p.num_cameras; ++c) ordering->AddElementToGroup(p.camera(c), 1);
  ceres::Solver::Options opt;
  set_ceres_options(o, ordering, &opt);
  ceres::Solver::Summary s;
  ceres::Solve(opt, &problem, &s);
  return ceres_run(s, analytic ? "ceres_analytic" : "ceres_autodiff", o.threads);
}

BalProblem make_synthetic_bal(int cameras, int points_per_camera, int overlap, unsigned seed) {
  std::mt19937 g(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  BalProblem p;
  p.num_cameras = cameras;
  p.cameras.resize(static_cast<std::size_t>(9 * cameras));
  for (int c = 0; c < cameras; ++c) {
    // Camera c at x = c along a line, looking down -z (BAL convention), t = -R * center.
    double* cam = p.camera(c);
    const Vec3 w(0.01 * n(g), 0.01 * n(g), 0.01 * n(g));
    const Vec3 center(static_cast<double>(c), 0.0, 0.0);
    const Vec3 t = -(SO3::exp(w) * center);
    for (int k = 0; k < 3; ++k) cam[k] = w[k], cam[3 + k] = t[k];
    cam[6] = 500.0, cam[7] = -0.05, cam[8] = 0.01;
  }
  for (int c = 0; c + overlap <= cameras; ++c) {
    for (int k = 0; k < points_per_camera; ++k) {
      const Vec3 X(c + 0.5 * (overlap - 1) + 0.3 * n(g), 0.5 * n(g), -4.0 - std::abs(n(g)));
      const int id = p.num_points++;
      for (int i = 0; i < 3; ++i) p.points.push_back(X[i]);
      for (int o = 0; o < overlap; ++o) {
        Eigen::Vector2d uv;
        if (!SnavelyFactor::project(p.camera(c + o), X.data(), &uv)) continue;
        p.observations.push_back({c + o, id, uv + 0.5 * Eigen::Vector2d(n(g), n(g))});
      }
    }
  }
  // Perturb the start.
  for (double& x : p.points) x += 0.02 * n(g);
  for (int c = 0; c < cameras; ++c)
    for (int k = 0; k < 6; ++k) p.camera(c)[k] += 0.002 * n(g);
  return p;
}

}  // namespace sulvio::tools
