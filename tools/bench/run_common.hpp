// Internal to the benchmarks: the one place where the LM set-up shared by sulvio and Ceres is written,
// so that every benchmark compares the two under identical options, and summaries become BalRun rows.
#pragma once

#include <ceres/ceres.h>

#include "bench/bal_runs.hpp"
#include "sulvio/solver/solver.hpp"

namespace sulvio::tools {

/// sulvio options for a run: threads, backend, and either exactly K iterations without early stop
/// or the default tolerances.
solver::SolverOptions sulvio_options(const BalRunOptions& o);
BalRun sulvio_run(const solver::SolverSummary& s, int threads);

/// Ceres options for the same run: SPARSE_SCHUR over SuiteSparse, Jacobi scaling, the given
/// elimination ordering (landmarks in group 0), silent.
void set_ceres_options(const BalRunOptions& o, ceres::ParameterBlockOrdering* ordering, ceres::Solver::Options* opt);
BalRun ceres_run(const ceres::Solver::Summary& s, const std::string& name, int threads);

}  // namespace sulvio::tools
