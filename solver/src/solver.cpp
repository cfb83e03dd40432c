#include "sulvio/solver/solver.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>

#include "linear_system.hpp"
#include "thread_pool.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::solver {
namespace {
using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }
}  // namespace

std::string to_string(LinearSolverType t) {
  switch (t) {
    case LinearSolverType::kAuto: return "auto";
    case LinearSolverType::kDense: return "dense";
    case LinearSolverType::kCholmod: return "cholmod";
  }
  return "?";
}

std::string to_string(Termination t) {
  switch (t) {
    case Termination::kConvergence: return "CONVERGENCE";
    case Termination::kNoConvergence: return "NO_CONVERGENCE";
    case Termination::kFailure: return "FAILURE";
    case Termination::kRankDeficient: return "RANK_DEFICIENT";
  }
  return "?";
}

bool SolverOptions::is_valid(std::string* why) const {
  auto fail = [&](const char* m) {
    if (why) *why = m;
    return false;
  };
  if (max_iterations < 0) return fail("max_iterations must be >= 0");
  if (!(max_time_s > 0.0)) return fail("max_time_s must be > 0");
  if (function_tolerance < 0.0 || gradient_tolerance < 0.0 || parameter_tolerance < 0.0) return fail("tolerances must be >= 0");
  if (!(initial_trust_region_radius > 0.0) || !(max_trust_region_radius >= initial_trust_region_radius))
    return fail("need 0 < initial_trust_region_radius <= max_trust_region_radius");
  if (!(min_trust_region_radius > 0.0)) return fail("min_trust_region_radius must be > 0");
  if (!(min_relative_decrease > 0.0 && min_relative_decrease < 1.0)) return fail("min_relative_decrease must be in (0, 1)");
  if (!(min_lm_diagonal > 0.0 && max_lm_diagonal >= min_lm_diagonal)) return fail("need 0 < min_lm_diagonal <= max_lm_diagonal");
  if (num_threads < 1) return fail("num_threads must be >= 1");
  if (dense_max_dim < 0) return fail("dense_max_dim must be >= 0");
  if (!(dense_flop_ratio > 0.0)) return fail("dense_flop_ratio must be > 0");
  if (max_consecutive_invalid_steps < 1) return fail("max_consecutive_invalid_steps must be >= 1");
  return true;
}

std::string SolverSummary::brief() const {
  char buf[256];
  std::snprintf(buf, sizeof buf, "%s after %d iterations (%d ok, %d rejected): cost %.9g -> %.9g in %.3f s [%s, Nr=%d, %d landmarks]",
                to_string(termination).c_str(), iterations, successful_steps, unsuccessful_steps, initial_cost, final_cost,
                times.total_s, to_string(linear_solver_used).c_str(), reduced_dim, eliminated_blocks);
  return std::string(buf) + (message.empty() ? "" : ": " + message);
}

Solver::Solver(const Problem& problem, Values& values, SolverOptions options)
    : problem_(problem), values_(values), options_(std::move(options)) {
  std::string why;
  SULVIO_ASSERT(options_.is_valid(&why), why.c_str());
  pool_ = std::make_unique<ThreadPool>(options_.num_threads);
}

Solver::~Solver() = default;

void Solver::set_options(const SolverOptions& options) {
  std::string why;
  SULVIO_ASSERT(options.is_valid(&why), why.c_str());
  SULVIO_ASSERT(options.num_threads == options_.num_threads, "the thread count is fixed at construction");
  const bool structural = options.linear_solver != options_.linear_solver || options.dense_max_dim != options_.dense_max_dim ||
                          options.dense_flop_ratio != options_.dense_flop_ratio || options.jacobi_scaling != options_.jacobi_scaling;
  options_ = options;
  if (structural) system_.reset();  // the backend choice and scaling are made at build time
}

bool Solver::ensure_system() {
  if (system_ && problem_version_ == problem_.structure_version() && values_version_ == values_.structure_version()) return false;
  if (system_) {
    system_->rebuild(values_);
  } else {
    system_ = std::make_unique<LinearSystem>(problem_, values_, options_, pool_.get());
  }
  problem_version_ = problem_.structure_version();
  values_version_ = values_.structure_version();
  return true;
}

SolverSummary Solver::solve() {
  const auto t_start = Clock::now();
  SolverSummary sum;
  auto t0 = Clock::now();
  ensure_system();
  system_->set_options(options_);
  sum.linear_solver_used = system_->backend();
  sum.reduced_dim = system_->reduced_dim();
  sum.sparse_flop_ratio = system_->sparse_flop_ratio();
  sum.eliminated_blocks = system_->eliminated_blocks();
  sum.times.setup_s = since(t0);
  auto finish = [&](Termination t, std::string msg) {
    sum.termination = t;
    sum.message = std::move(msg);
    sum.times.total_s = since(t_start);
    return sum;
  };

  const bool lm = options_.algorithm == Algorithm::kLevenbergMarquardt;
  double cost = 0.0;
  t0 = Clock::now();
  if (!system_->linearize(values_, &cost, /*compute_scaling=*/true)) {
    sum.times.linearize_s += since(t0);
    return finish(Termination::kFailure, "residual or Jacobian evaluation failed at the initial point");
  }
  linearized_data_ = values_.data_version();
  // Back to the last linearized point (a rejected or discarded candidate): its residuals hold again.
  auto restore = [&](const std::vector<double>& point) {
    values_.set_raw(point);
    linearized_data_ = values_.data_version();
  };
  sum.times.linearize_s += since(t0);
  sum.initial_cost = sum.final_cost = cost;
  {
    IterationSummary it;
    it.cost = cost;
    it.gradient_max_norm = system_->gradient_max_norm();
    it.trust_region_radius = options_.initial_trust_region_radius;
    it.step_is_valid = it.step_is_successful = true;
    it.time_s = since(t_start);
    sum.per_iteration.push_back(it);
  }
  if (system_->gradient_max_norm() <= options_.gradient_tolerance) {
    return finish(Termination::kConvergence, "gradient tolerance reached at the initial point");
  }

  double radius = options_.initial_trust_region_radius;
  double decrease_factor = 2.0;
  int invalid_in_a_row = 0;
  double x_norm = values_.ambient_norm();
  Eigen::VectorXd delta;
  std::vector<double> saved;

  while (true) {
    if (sum.iterations >= options_.max_iterations) {
      return finish(Termination::kNoConvergence, "maximum number of iterations reached");
    }
    if (since(t_start) >= options_.max_time_s) return finish(Termination::kNoConvergence, "maximum solver time reached");
    const auto t_iter = Clock::now();
    ++sum.iterations;
    IterationSummary it;
    it.iteration = sum.iterations;

    double model_change = 0.0;
    const auto status = system_->solve(lm ? 1.0 / radius : 0.0, &delta, &model_change, &sum.times);
    if (!lm && status == LinearSystem::SolveStatus::kRankDeficient) {
      return finish(Termination::kRankDeficient,
                    "the normal equations are singular (free gauge or unobservable variables); fix variables or use LM");
    }
    it.step_is_valid = status == LinearSystem::SolveStatus::kOk && model_change > 0.0 && delta.allFinite();
    if (!it.step_is_valid) {
      if (!lm) return finish(Termination::kFailure, "Gauss-Newton step is invalid (no model decrease)");
      if (++invalid_in_a_row >= options_.max_consecutive_invalid_steps) {
        return finish(Termination::kFailure, "too many consecutive invalid steps (linear solver failed or no model decrease)");
      }
      radius /= decrease_factor;
      decrease_factor *= 2.0;
      ++sum.unsuccessful_steps;
      it.cost = cost;
      it.gradient_max_norm = sum.per_iteration.back().gradient_max_norm;
      it.trust_region_radius = radius;
      it.time_s = since(t_iter);
      sum.per_iteration.push_back(it);
      if (radius <= options_.min_trust_region_radius) return finish(Termination::kConvergence, "minimum trust region radius reached");
      continue;
    }
    invalid_in_a_row = 0;

    // Candidate point.
    t0 = Clock::now();
    saved = values_.raw();
    system_->retract(values_, delta);
    double step2 = 0.0;
    for (std::size_t i = 0; i < saved.size(); ++i) step2 += (values_.raw()[i] - saved[i]) * (values_.raw()[i] - saved[i]);
    it.step_norm = std::sqrt(step2);
    sum.times.update_s += since(t0);
    if (it.step_norm <= options_.parameter_tolerance * (x_norm + options_.parameter_tolerance)) {
      restore(saved);
      it.cost = cost;
      sum.per_iteration.push_back(it);
      return finish(Termination::kConvergence, "parameter tolerance reached");
    }
    // The candidate is linearized, not only evaluated: most steps are accepted, and then its
    // linearization is the next one (a rejected step wastes the Jacobians, about one cost
    // evaluation's time).
    t0 = Clock::now();
    double candidate_cost = 0.0;
    if (!system_->linearize_candidate(values_, &candidate_cost)) candidate_cost = std::numeric_limits<double>::infinity();
    sum.times.linearize_s += since(t0);
    it.cost_change = cost - candidate_cost;
    if (std::abs(it.cost_change) <= options_.function_tolerance * cost) {
      // As Ceres: stop at the current (last accepted) point; the candidate is discarded.
      restore(saved);
      it.cost = cost;
      it.trust_region_radius = radius;
      it.gradient_max_norm = sum.per_iteration.back().gradient_max_norm;
      it.time_s = since(t_iter);
      sum.per_iteration.push_back(it);
      return finish(Termination::kConvergence, "function tolerance reached");
    }
    if (!lm && !std::isfinite(candidate_cost)) {
      restore(saved);
      return finish(Termination::kFailure, "residual or Jacobian evaluation failed at the Gauss-Newton step");
    }
    it.relative_decrease = it.cost_change / model_change;
    // Gauss-Newton takes every step, uphill ones included (there is no trust region to shrink).
    const bool accept = lm ? it.relative_decrease > options_.min_relative_decrease : true;
    if (accept) {
      cost = candidate_cost;
      x_norm = values_.ambient_norm();
      system_->accept_candidate();  // accepted means finite, so its linearization succeeded
      linearized_data_ = values_.data_version();
      ++sum.successful_steps;
      if (lm) {
        const double q = 2.0 * it.relative_decrease - 1.0;
        radius = std::min(options_.max_trust_region_radius, radius / std::max(1.0 / 3.0, 1.0 - q * q * q));
        decrease_factor = 2.0;
      }
      it.step_is_successful = true;
      it.gradient_max_norm = system_->gradient_max_norm();
    } else {
      restore(saved);
      radius /= decrease_factor;
      decrease_factor *= 2.0;
      ++sum.unsuccessful_steps;
      it.gradient_max_norm = sum.per_iteration.back().gradient_max_norm;
    }
    it.cost = cost;
    sum.final_cost = cost;
    it.trust_region_radius = radius;
    it.time_s = since(t_iter);
    sum.per_iteration.push_back(it);
    if (it.step_is_successful && it.gradient_max_norm <= options_.gradient_tolerance) {
      return finish(Termination::kConvergence, "gradient tolerance reached");
    }
    if (lm && radius <= options_.min_trust_region_radius) {
      return finish(Termination::kConvergence, "minimum trust region radius reached");
    }
  }
}

bool Solver::relinearize() {
  double cost;
  // Jacobi scale from this linearization: the scale only conditions the solve; covariances and
  // reduced systems are unscaled at the end.
  if (!system_->linearize(values_, &cost, /*compute_scaling=*/true)) return false;
  linearized_data_ = values_.data_version();
  return true;
}

LinearizedResidual Solver::linearized_residual(FactorId id) const {
  LinearizedResidual out;
  if (!system_ || problem_version_ != problem_.structure_version() || values_version_ != values_.structure_version() ||
      linearized_data_ != values_.data_version())
    return out;
  out.r = system_->linearized_residual(id, &out.dim, &out.squared_norm);
  return out;
}

bool Solver::marginal_covariances(const std::vector<VarId>& vars, std::vector<Eigen::MatrixXd>* covs) {
  covs->assign(vars.size(), Eigen::MatrixXd());
  ensure_system();
  if (!relinearize()) return false;
  if (!system_->factorize_undamped()) return false;
  bool all = true;
  for (std::size_t k = 0; k < vars.size(); ++k) all &= system_->covariance_from_factorization(vars[k], &(*covs)[k]);
  return all;
}

bool Solver::joint_marginal_covariance(const std::vector<VarId>& vars, Eigen::MatrixXd* cov) {
  ensure_system();
  if (!relinearize()) return false;
  if (!system_->factorize_undamped()) return false;
  return system_->joint_covariance_from_factorization(vars, cov);
}

int Solver::degenerate_landmarks() const { return system_ ? system_->degenerate_landmarks() : 0; }

bool Solver::reduced_normal_equations(std::vector<VarId>* order, Eigen::MatrixXd* H, Eigen::VectorXd* b) {
  ensure_system();
  if (!relinearize()) return false;
  return system_->reduced_normal_equations(order, H, b);
}

bool Solver::marginal_covariance(VarId v, Eigen::MatrixXd* cov) {
  std::vector<Eigen::MatrixXd> covs;
  const bool ok = marginal_covariances({v}, &covs);
  *cov = covs.front();
  return ok;
}

}  // namespace sulvio::solver
