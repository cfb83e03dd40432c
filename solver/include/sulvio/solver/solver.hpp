// Sparse nonlinear least squares: Levenberg-Marquardt (trust region) or Gauss-Newton over a Problem,
// with landmarks eliminated by a Schur complement and the reduced system solved by CHOLMOD
// (supernodal Cholesky, symbolic analysis reused across iterations) or by dense Cholesky when small.
//
// Normal equations, with J = [F E] split into reduced (poses, velocities, biases, cameras) and
// eliminated (landmark) columns, D the LM damping and g = J^T r:
//
//   [ F'F + Df   F'E      ] [dy]     [ F'r ]
//   [ E'F        E'E + De ] [dz] = - [ E'r ]
//
// E'E + De is block diagonal (one 3x3 or 1x1 block V_p per landmark), so
//
//   S  = F'F + Df - sum_p W_p' V_p^-1 W_p,            W_p = E_p' F  (landmark p's rows)
//   S dy = -(F'r - sum_p W_p' V_p^-1 E_p'r)
//   dz_p = -V_p^-1 (E_p'r + W_p dy)
//
// Trust-region LM as Ceres' TrustRegionMinimizer with its LevenbergMarquardtStrategy (Madsen,
// Nielsen, Tingleff, "Methods for Non-Linear Least Squares Problems", 2004, for the radius update):
//   D = diag(J'J) clamped to [min_lm_diagonal, max_lm_diagonal], divided by the radius mu;
//   rho = (cost - cost_new) / model_decrease; accept if rho > min_relative_decrease;
//   accepted: mu /= max(1/3, 1 - (2 rho - 1)^3), nu = 2;  rejected: mu /= nu, nu *= 2.
// Jacobi scaling: columns of J are scaled by 1 / (1 + |J_col|) computed once at the initial point.
#pragma once

#include <string>
#include <vector>

#include "sulvio/solver/problem.hpp"

namespace sulvio::solver {

enum class Algorithm { kLevenbergMarquardt, kGaussNewton };
enum class LinearSolverType { kAuto, kDense, kCholmod };
std::string to_string(LinearSolverType t);

struct SolverOptions {
  Algorithm algorithm = Algorithm::kLevenbergMarquardt;
  LinearSolverType linear_solver = LinearSolverType::kAuto;
  /// kAuto: dense Cholesky up to this reduced dimension; above it CHOLMOD, unless CHOLMOD's own flop
  /// count of the factor is at least dense_flop_ratio * n^3/3 (then dense again). Both measured with
  /// `sulvio bench-linear` on this 2-core machine (docs/solver.md).
  /// Measured (bench-linear, 2026-12-13): dense wins below n = 200 whatever the fill; above, dense wins
  /// once CHOLMOD's flops exceed ~5% of n^3/3 (n = 450: ratio 0.062 dense 1.6x faster; n = 630:
  /// ratio 0.033 CHOLMOD 1.6x faster; n = 1350: ratio 0.047 CHOLMOD 2.7x faster).
  int dense_max_dim = 200;
  double dense_flop_ratio = 0.05;

  int max_iterations = 50;
  double max_time_s = 1e9;
  /// Stop when |cost change| <= function_tolerance * cost.
  double function_tolerance = 1e-6;
  /// Stop when max |J'r| (unscaled tangent) <= gradient_tolerance after a successful step.
  double gradient_tolerance = 1e-10;
  /// Stop when |step| <= parameter_tolerance * (|x| + parameter_tolerance).
  double parameter_tolerance = 1e-8;

  double initial_trust_region_radius = 1e4;
  double max_trust_region_radius = 1e16;
  double min_trust_region_radius = 1e-32;
  double min_relative_decrease = 1e-3;
  double min_lm_diagonal = 1e-6;
  double max_lm_diagonal = 1e32;
  int max_consecutive_invalid_steps = 5;
  bool jacobi_scaling = true;

  int num_threads = 1;

  bool is_valid(std::string* why) const;
};

enum class Termination {
  kConvergence,    ///< a tolerance was met
  kNoConvergence,  ///< iteration or time limit
  kFailure,        ///< evaluation failed at the initial point, or repeated invalid steps
  kRankDeficient,  ///< Gauss-Newton: the normal equations are singular (gauge freedom, degenerate data)
};
std::string to_string(Termination t);

struct IterationSummary {
  int iteration = 0;
  double cost = 0.0;
  double cost_change = 0.0;
  double gradient_max_norm = 0.0;
  double step_norm = 0.0;
  double relative_decrease = 0.0;
  double trust_region_radius = 0.0;
  bool step_is_valid = false;
  bool step_is_successful = false;
  double time_s = 0.0;
};

struct PhaseTimes {
  double setup_s = 0.0;        ///< structure, symbolic analysis
  double linearize_s = 0.0;    ///< residuals + Jacobians at the start and at every candidate point
  double schur_s = 0.0;        ///< building the reduced system
  double factorize_s = 0.0;    ///< numeric Cholesky + triangular solves
  double backsub_s = 0.0;      ///< landmark back-substitution and model cost
  double update_s = 0.0;       ///< retraction and bookkeeping
  double total_s = 0.0;
};

struct SolverSummary {
  Termination termination = Termination::kFailure;
  std::string message;
  int iterations = 0;  ///< linear solves attempted (successful + unsuccessful), as Ceres counts
  int successful_steps = 0;
  int unsuccessful_steps = 0;
  double initial_cost = 0.0;
  double final_cost = 0.0;
  std::vector<IterationSummary> per_iteration;  ///< [0] is the initial point
  PhaseTimes times;
  LinearSolverType linear_solver_used = LinearSolverType::kDense;
  int reduced_dim = 0;
  double sparse_flop_ratio = 0.0;  ///< CHOLMOD flops / (n^3/3) when the pattern was analysed
  int eliminated_blocks = 0;
  /// True if the values hold a usable solution (every termination but a failure at the start).
  bool usable() const { return termination != Termination::kFailure || iterations > 0; }
  std::string brief() const;
};

/// A factor's residual at the solver's last linearization (see Solver::linearized_residual).
struct LinearizedResidual {
  const double* r = nullptr;  ///< unwhitened residual, dim entries; valid until the next solve or covariance call
  int dim = 0;
  double squared_norm = 0.0;  ///< |L r|^2, whitened, before the loss
  explicit operator bool() const { return r != nullptr; }
};

class LinearSystem;
class ThreadPool;

/// Solves a Problem in place on a Values store. A Solver is meant to live as long as its problem: it
/// keeps its threads, and its structure analysis while the problem's and the values' structure
/// versions stay the same (re-weighted factors and new values re-use it; an added or removed factor
/// or variable rebuilds it, reusing the buffers). Keep it to ask for covariances after a solve.
class Solver {
 public:
  Solver(const Problem& problem, Values& values, SolverOptions options = {});
  ~Solver();
  Solver(const Solver&) = delete;
  Solver& operator=(const Solver&) = delete;

  SolverSummary solve();
  /// Change options between solves (thread count excluded: it is fixed at construction).
  void set_options(const SolverOptions& options);
  const SolverOptions& options() const { return options_; }

  /// Marginal covariance (in the tangent space) of one variable at the current values, from the
  /// undamped normal equations. Returns false when the system is singular (e.g. free gauge) or the
  /// variable is constant. Works for reduced and eliminated variables. Each call relinearizes and
  /// refactorizes; use marginal_covariances() for many variables.
  bool marginal_covariance(VarId v, Eigen::MatrixXd* cov);
  /// Marginal covariances of many variables from one linearization and factorization (what the
  /// learners need for every landmark). A landmark whose own block is singular (seen once, or along
  /// one ray) is left out of the system and gets an empty entry; the others are still computed.
  /// False if any entry failed.
  bool marginal_covariances(const std::vector<VarId>& vars, std::vector<Eigen::MatrixXd>* covs);
  /// Joint covariance of several reduced (not eliminated, not constant) variables, cross blocks
  /// included, in the order given (e.g. two poses, for a relative pose). False if singular.
  bool joint_marginal_covariance(const std::vector<VarId>& vars, Eigen::MatrixXd* cov);
  /// Landmarks left out of the last covariance computation as degenerate.
  int degenerate_landmarks() const;
  /// The undamped Gauss-Newton system at the current values with the eliminated variables Schur-
  /// complemented out: H dx = -b over the reduced variables (listed in column order in `order`),
  /// unscaled tangent coordinates, robust weights applied. Degenerate landmarks are left out.
  bool reduced_normal_equations(std::vector<VarId>* order, Eigen::MatrixXd* H, Eigen::VectorXd* b);

  /// A factor's unwhitened residual and whitened squared norm at the last linearization, which is at
  /// the values solve() ended with (every termination leaves the last linearized point), or at those
  /// a covariance call used. A caller that classifies inliers or reads residuals after a solve need
  /// not evaluate every factor again. Empty if the factor is inactive, if the problem's structure or
  /// weights changed since (a removed or added factor, set_sqrt_info, set_loss), if the values were
  /// written since (Values::data_version(), e.g. a caller restoring an earlier state), or if the
  /// last linearization failed.
  LinearizedResidual linearized_residual(FactorId id) const;

 private:
  /// Build or rebuild the linear system if the structure changed; true if it did.
  bool ensure_system();
  /// Linearize at the current values (Jacobi scale recomputed) for a covariance or reduced system.
  bool relinearize();
  const Problem& problem_;
  Values& values_;
  SolverOptions options_;
  std::unique_ptr<ThreadPool> pool_;
  std::unique_ptr<LinearSystem> system_;
  std::uint64_t problem_version_ = 0, values_version_ = 0;  ///< structure system_ was built for
  /// values_.data_version() when the values were last at the system's linearization point.
  std::uint64_t linearized_data_ = 0;
};

}  // namespace sulvio::solver
