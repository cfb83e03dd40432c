// sulvio bench-linear: dense Cholesky against CHOLMOD on reduced systems of BA problems of growing
// size and bandwidth, to set the solver's automatic choice (SolverOptions::dense_max_dim,
// dense_flop_ratio) from measurement.
#include <spdlog/spdlog.h>

#include <cstdio>
#include <memory>

#include "bench/bal_runs.hpp"
#include "sulvio/commands.hpp"

namespace sulvio::tools {
namespace {

struct LinearArgs {
  std::vector<int> cameras = {10, 20, 35, 50, 70, 100, 150};
  std::vector<int> overlaps = {3, 8, 20};
  int iterations = 4;
};

int run_bench_linear(const LinearArgs& a) {
  std::printf("bench-linear: %d LM iterations per run, factorization time per iteration (assembly included)\n\n", a.iterations);
  std::printf("  %7s %7s %5s %10s %12s %12s %8s  %s\n", "cameras", "overlap", "n", "flop ratio", "dense ms", "cholmod ms",
              "ratio", "faster");
  for (int overlap : a.overlaps) {
    for (int nc : a.cameras) {
      if (overlap > nc) continue;
      const BalProblem p = make_synthetic_bal(nc, 40, overlap, 7);
      BalRunOptions o;
      o.iterations = a.iterations;
      o.linear_solver = "dense";
      const BalRun d = run_sulvio(p, o);
      o.linear_solver = "cholmod";
      const BalRun c = run_sulvio(p, o);
      const double td = 1e3 * d.phases.at("factorize") / d.iterations;
      const double tc = 1e3 * c.phases.at("factorize") / c.iterations;
      std::printf("  %7d %7d %5d %10.3f %12.3f %12.3f %8.2f  %s\n", nc, overlap, c.reduced_dim, c.sparse_flop_ratio, td, tc,
                  tc / td, td <= tc ? "dense" : "cholmod");
    }
  }
  std::printf("\n  flop ratio = CHOLMOD's factorization flops / (n^3/3); ratio = cholmod ms / dense ms.\n");
  return 0;
}

}  // namespace

Action register_bench_linear(CLI::App& app) {
  auto a = std::make_shared<LinearArgs>();
  app.add_option("--cameras", a->cameras, "Camera counts (reduced dimension 9 per camera)")->capture_default_str();
  app.add_option("--overlaps", a->overlaps, "Consecutive cameras that see each point (bandwidth)")->capture_default_str();
  app.add_option("--iterations", a->iterations, "LM iterations per run")->check(CLI::PositiveNumber)->capture_default_str();
  return [a] { return run_bench_linear(*a); };
}

}  // namespace sulvio::tools
