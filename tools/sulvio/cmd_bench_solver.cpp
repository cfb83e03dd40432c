// sulvio bench-solver: sulvio against Ceres (autodiff and analytic) on the identical BAL problem.
#include <spdlog/spdlog.h>

#include <cstdio>
#include <fstream>
#include <memory>

#include "bench/bal_runs.hpp"
#include "common/json_io.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio::tools {
namespace {

using nlohmann::ordered_json;

struct BenchArgs {
  std::string bal, json, linear = "auto", loss = "none";
  double loss_scale = 1.0;
  std::vector<int> threads = {1};
  int iterations = 0;
  std::vector<std::string> solvers = {"sulvio", "ceres_autodiff", "ceres_analytic"};
};

int run_bench(const BenchArgs& a) {
  const BalProblem p = read_bal(a.bal);
  spdlog::info("{}: {} cameras, {} points, {} observations", a.bal, p.num_cameras, p.num_points, p.observations.size());
  std::vector<BalRun> runs;
  for (int t : a.threads) {
    BalRunOptions o;
    o.threads = t;
    o.iterations = a.iterations;
    o.linear_solver = a.linear;
    o.loss = a.loss;
    o.loss_scale = a.loss_scale;
    for (const std::string& s : a.solvers) {
      spdlog::debug("running {} with {} thread(s)", s, t);
      if (s == "sulvio") runs.push_back(run_sulvio(p, o));
      if (s == "ceres_autodiff") runs.push_back(run_ceres(p, o, false));
      if (s == "ceres_analytic") runs.push_back(run_ceres(p, o, true));
    }
  }

  const double nobs = static_cast<double>(p.observations.size());
  std::printf("bench-solver %s: %d cameras, %d points, %zu observations, %s, loss %s\n\n", a.bal.c_str(), p.num_cameras,
              p.num_points, p.observations.size(),
              a.iterations > 0 ? ("exactly " + std::to_string(a.iterations) + " LM iterations").c_str() : "run to convergence",
              a.loss == "none" ? "none" : (a.loss + " " + std::to_string(a.loss_scale) + " px").c_str());
  std::printf("  %-15s %3s %5s %17s %17s %9s %10s %11s %9s  %s\n", "solver", "thr", "iter", "initial cost", "final cost",
              "total s", "ms/iter", "us/obs/iter", "vs ceres", "termination");
  for (const BalRun& r : runs) {
    double ref = 0.0;
    for (const BalRun& q : runs)
      if (q.solver == "ceres_autodiff" && q.threads == r.threads) ref = q.per_iteration_s;
    char ratio[32] = "-";
    if (ref > 0.0) std::snprintf(ratio, sizeof ratio, "%.3f", r.per_iteration_s / ref);
    std::printf("  %-15s %3d %5d %17.10e %17.10e %9.3f %10.3f %11.3f %9s  %s\n", r.solver.c_str(), r.threads, r.iterations,
                r.initial_cost, r.final_cost, r.total_s, 1e3 * r.per_iteration_s, 1e6 * r.per_iteration_s / nobs, ratio,
                r.termination.c_str());
  }
  std::printf("\n  'vs ceres' = time per iteration relative to ceres_autodiff at the same thread count.\n");
  for (const BalRun& r : runs) {
    std::printf("  %s/%d phases [s]:", r.solver.c_str(), r.threads);
    for (const auto& [k, v] : r.phases) std::printf(" %s %.4f", k.c_str(), v);
    std::printf("\n");
  }
  // Same final cost after the same iterations: relative difference to sulvio's.
  for (const BalRun& r : runs) {
    for (const BalRun& q : runs) {
      if (r.solver == "sulvio" && q.solver != "sulvio" && q.threads == r.threads && q.final_cost > 0.0) {
        std::printf("  final cost sulvio vs %s (%d thr): relative difference %.3e\n", q.solver.c_str(), q.threads,
                    std::abs(r.final_cost - q.final_cost) / q.final_cost);
      }
    }
  }

  if (!a.json.empty()) {
    ordered_json j;
    j["bal"] = a.bal;
    j["problem"] = {{"cameras", p.num_cameras}, {"points", p.num_points}, {"observations", p.observations.size()}};
    j["fixed_iterations"] = a.iterations;
    j["loss"] = a.loss;
    j["loss_scale"] = a.loss_scale;
    j["runs"] = ordered_json::array();
    for (const BalRun& r : runs) {
      j["runs"].push_back({{"solver", r.solver},
                           {"threads", r.threads},
                           {"iterations", r.iterations},
                           {"successful_iterations", r.successful},
                           {"initial_cost", r.initial_cost},
                           {"final_cost", r.final_cost},
                           {"total_s", r.total_s},
                           {"per_iteration_s", r.per_iteration_s},
                           {"us_per_observation_iteration", 1e6 * r.per_iteration_s / nobs},
                           {"termination", r.termination},
                           {"phases", ordered_json(r.phases)}});
    }
    write_json_file(a.json, j);
    spdlog::info("wrote {}", a.json);
  }
  return 0;
}

}  // namespace

Action register_bench_solver(CLI::App& app) {
  auto a = std::make_shared<BenchArgs>();
  app.add_option("--bal", a->bal, "BAL problem file")->required()->check(CLI::ExistingFile);
  app.add_option("--threads", a->threads, "Thread counts to run (each solver gets the same)")->capture_default_str();
  app.add_option("--iterations", a->iterations,
                 "Exactly K LM iterations for every solver, no early stop (0: each runs to its own convergence "
                 "with the same tolerances)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--solvers", a->solvers, "Subset of sulvio ceres_autodiff ceres_analytic")
      ->check(CLI::IsMember({"sulvio", "ceres_autodiff", "ceres_analytic"}))
      ->capture_default_str();
  app.add_option("--linear", a->linear, "sulvio's reduced-system solver")
      ->check(CLI::IsMember({"auto", "dense", "cholmod"}))
      ->capture_default_str();
  app.add_option("--loss", a->loss, "Robust loss for every observation, the same in every solver")
      ->check(CLI::IsMember({"none", "huber", "cauchy"}))
      ->capture_default_str();
  app.add_option("--loss-scale", a->loss_scale, "Loss scale a [px]")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--json", a->json, "Write the results as JSON to this file");
  return [a] { return run_bench(*a); };
}

}  // namespace sulvio::tools
