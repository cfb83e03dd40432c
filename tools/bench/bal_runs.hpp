// The solver benchmark on BAL problems: the same problem, start, loss and LM constants for sulvio and
// for Ceres (SPARSE_SCHUR over SuiteSparse, points eliminated first, Jacobi scaling).
#pragma once

#include <map>
#include <string>

#include "sulvio/core/bal.hpp"

namespace sulvio::tools {

struct BalRunOptions {
  int threads = 1;
  int iterations = 0;  ///< > 0: exactly this many LM iterations, no early stop; 0: run to convergence
  int max_iterations = 100;
  std::string linear_solver = "auto";  ///< sulvio only: auto | dense | cholmod
  std::string loss = "none";           ///< none | huber | cauchy (same definition in both solvers)
  double loss_scale = 1.0;             ///< a in pixels
};

struct BalRun {
  std::string solver;
  int threads = 1;
  int iterations = 0;
  int successful = 0;
  double initial_cost = 0.0, final_cost = 0.0;
  double total_s = 0.0;          ///< wall time of the whole solve, set-up included
  double per_iteration_s = 0.0;  ///< (total - set-up) / iterations
  std::string termination;
  std::map<std::string, double> phases;  ///< seconds
  int reduced_dim = 0;                   ///< sulvio only
  double sparse_flop_ratio = 0.0;        ///< sulvio only: CHOLMOD flops / (n^3/3), if analysed
};

/// A synthetic BAL problem: cameras on a line, each point seen by `overlap` consecutive cameras
/// (a banded reduced system whose bandwidth is the overlap), 0.5 px noise, perturbed start.
BalProblem make_synthetic_bal(int cameras, int points_per_camera, int overlap, unsigned seed);

BalRun run_sulvio(const BalProblem& problem, const BalRunOptions& options);
/// analytic = false: Ceres AutoDiffCostFunction (what Ceres' bundle_adjuster uses); true: the
/// analytic Jacobians of sulvio::SnavelyFactor wrapped in a SizedCostFunction.
BalRun run_ceres(const BalProblem& problem, const BalRunOptions& options, bool analytic);

}  // namespace sulvio::tools
