// The solver benchmark on any sulvio problem (a recorded VIO window, a synthetic one): sulvio's own
// Solver, and Ceres on the very same Factor objects through an adapter, with the same start, losses,
// LM constants and iteration count. Eliminated variables are Ceres' first elimination group.
#pragma once

#include <string>

#include "bench/bal_runs.hpp"
#include "sulvio/solver/problem.hpp"
#include "sulvio/solver/values.hpp"

namespace sulvio::tools {

/// A fresh Solver on a copy of the values: total_s includes its set-up (symbolic analysis, buffers).
BalRun run_sulvio_problem(const solver::Problem& problem, const solver::Values& values, const BalRunOptions& options);

/// Ceres' linear solver for run_ceres_problem: "sparse_schur" (SuiteSparse) or "dense_schur".
/// total_s is Ceres' Solve() (its preprocessing included); building the ceres::Problem from the
/// factors is reported as the phase "build" and is not in total_s.
BalRun run_ceres_problem(const solver::Problem& problem, const solver::Values& values, const BalRunOptions& options,
                         const std::string& linear_solver);

}  // namespace sulvio::tools
