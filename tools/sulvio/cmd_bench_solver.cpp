// sulvio bench-solver: sulvio against Ceres (autodiff and analytic) on the identical BAL problem, or
// against Ceres' two Schur solvers on recorded VIO windows (`sulvio run --record-windows`).
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <fstream>
#include <memory>

#include "bench/bal_runs.hpp"
#include "bench/problem_runs.hpp"
#include "common/json_io.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/metrics.hpp"
#include "sulvio/estimator/window_record.hpp"

namespace sulvio::tools {
namespace {

using nlohmann::ordered_json;

struct BenchArgs {
  std::string bal, json, linear = "auto", loss = "none";
  std::vector<std::string> windows;
  std::vector<std::string> window_solvers;  ///< empty: all three
  int repeat = 3;
  double loss_scale = 1.0;
  std::vector<int> threads = {1};
  int iterations = 0;
  std::vector<std::string> solvers = {"sulvio", "ceres_autodiff", "ceres_analytic"};
};

/// One run as JSON, the same schema for BAL problems and recorded windows.
ordered_json run_json(const BalRun& r, double observations) {
  return {{"solver", r.solver},
          {"threads", r.threads},
          {"iterations", r.iterations},
          {"successful_iterations", r.successful},
          {"initial_cost", r.initial_cost},
          {"final_cost", r.final_cost},
          {"total_s", r.total_s},
          {"per_iteration_s", r.per_iteration_s},
          {"us_per_observation_iteration", 1e6 * r.per_iteration_s / observations},
          {"termination", r.termination},
          {"phases", ordered_json(r.phases)}};
}

/// Recorded windows: sulvio, Ceres SPARSE_SCHUR and DENSE_SCHUR on each, the same start, losses, LM
/// constants and iterations; each solver `repeat` times alternately, the fastest run of each kept.
int run_windows(const BenchArgs& a) {
  std::vector<std::string> solvers;
  for (const char* s : {"sulvio", "ceres_sparse_schur", "ceres_dense_schur"})
    if (a.window_solvers.empty() || std::find(a.window_solvers.begin(), a.window_solvers.end(), s) != a.window_solvers.end()) solvers.push_back(s);
  std::printf("bench-solver on %zu recorded window(s), %s, best of %d alternating runs (after one untimed run of each)\n\n", a.windows.size(),
              a.iterations > 0 ? ("exactly " + std::to_string(a.iterations) + " LM iterations").c_str() : "run to convergence", a.repeat);
  std::printf("  %-22s %3s %4s %5s %5s %4s %-19s %17s %17s %9s %8s %9s %9s\n", "window", "kf", "lm", "obs", "red", "thr", "solver", "initial cost",
              "final cost", "total ms", "ms/iter", "vs best", "cost diff");
  ordered_json windows = ordered_json::array();
  std::vector<double> total_ratio, iter_ms, cost_diff;
  for (const std::string& file : a.windows) {
    const estimator::RecordedWindow w = estimator::read_window_record(file);
    int keyframes = 0;
    for (solver::VarId v = 0; v < w.values.size(); ++v) keyframes += w.values.kind(v) == VarKind::kSE3;
    for (int t : a.threads) {
      BalRunOptions o;
      o.threads = t;
      o.iterations = a.iterations;
      o.linear_solver = a.linear;
      std::map<std::string, BalRun> best;
      if (&file == &a.windows.front() && t == a.threads.front()) {
        // One untimed run of each solver first: the process's first solves fault in their memory and
        // fill the caches, which would count against whichever runs first.
        for (const std::string& s : solvers)
          (void)(s == "sulvio" ? run_sulvio_problem(w.problem, w.values, o) : run_ceres_problem(w.problem, w.values, o, s.substr(6)));
      }
      for (int rep = 0; rep < a.repeat; ++rep) {
        for (const std::string& s : solvers) {
          BalRun r = s == "sulvio" ? run_sulvio_problem(w.problem, w.values, o) : run_ceres_problem(w.problem, w.values, o, s.substr(6));
          if (!best.count(s) || r.total_s < best[s].total_s) best[s] = r;
        }
      }
      // The reference: the faster of the Ceres settings that ran (sulvio itself if none did).
      std::string ref_name = solvers.front();
      for (const std::string& s : solvers)
        if (s != "sulvio" && (ref_name == "sulvio" || best[s].total_s < best[ref_name].total_s)) ref_name = s;
      const BalRun& ref = best[ref_name];
      const double ceres_best = ref.total_s;
      ordered_json jw;
      jw["window"] = file;
      jw["problem"] = {{"keyframes", keyframes}, {"landmarks", w.landmarks}, {"observations", w.observations},
                       {"keyframe_seq", w.info.keyframe_seq}, {"source", w.info.source}};
      jw["threads"] = t;
      jw["runs"] = ordered_json::array();
      for (const std::string& s : solvers) {
        const BalRun& r = best[s];
        const double diff = std::abs(r.final_cost - ref.final_cost) / ref.final_cost;
        std::printf("  %-22s %3d %4d %5d %5s %4d %-19s %17.10e %17.10e %9.3f %8.3f %9.3f %9.2e\n",
                    std::filesystem::path(file).filename().string().c_str(), keyframes, w.landmarks, w.observations,
                    s == "sulvio" ? std::to_string(r.reduced_dim).c_str() : "", t, s.c_str(), r.initial_cost, r.final_cost, 1e3 * r.total_s,
                    1e3 * r.per_iteration_s, r.total_s / ceres_best, diff);
        jw["runs"].push_back(run_json(r, w.observations));
      }
      if (!best.count("sulvio") || ref_name == "sulvio") {
        windows.push_back(jw);
        continue;
      }
      const BalRun& sv = best["sulvio"];
      const double speed = sv.total_s / ceres_best, cost = std::abs(sv.final_cost - ref.final_cost) / ref.final_cost;
      jw["sulvio_total_vs_ceres_best"] = speed;
      jw["final_cost_relative_difference"] = cost;
      if (t == 1) {
        total_ratio.push_back(speed);
        iter_ms.push_back(1e3 * sv.per_iteration_s);
        cost_diff.push_back(cost);
      }
      windows.push_back(jw);
    }
  }
  const ErrorStats ratio = compute_stats(total_ratio), ms = compute_stats(iter_ms), diff = compute_stats(cost_diff);
  if (!total_ratio.empty()) {
    std::printf("\n  1 thread, over %zu window(s): sulvio whole solve / Ceres' best setting median %.3f (max %.3f); sulvio ms per LM "
                "iteration median %.3f (max %.3f); final cost relative difference max %.2e\n",
                total_ratio.size(), ratio.median, ratio.max, ms.median, ms.max, diff.max);
  }
  std::printf("  'total ms' is the whole solve, set-up included (Ceres: Solve() with its preprocessing; building its Problem from the\n"
              "  factors is the phase 'build', not counted); 'vs best' against the faster of Ceres' two settings.\n");
  if (!a.json.empty()) {
    ordered_json j;
    j["windows"] = windows;
    j["fixed_iterations"] = a.iterations;
    j["repeat"] = a.repeat;
    if (!total_ratio.empty()) {
      j["summary"] = {{"sulvio_total_vs_ceres_best_median", ratio.median},
                      {"sulvio_total_vs_ceres_best_max", ratio.max},
                      {"sulvio_ms_per_iteration_median", ms.median},
                      {"sulvio_ms_per_iteration_max", ms.max},
                      {"final_cost_relative_difference_max", diff.max}};
    }
    write_json_file(a.json, j);
    spdlog::info("wrote {}", a.json);
  }
  return 0;
}

int run_bench(const BenchArgs& a) {
  if (!a.windows.empty()) return run_windows(a);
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
    for (const BalRun& r : runs) j["runs"].push_back(run_json(r, nobs));
    write_json_file(a.json, j);
    spdlog::info("wrote {}", a.json);
  }
  return 0;
}

}  // namespace

Action register_bench_solver(CLI::App& app) {
  auto a = std::make_shared<BenchArgs>();
  auto* bal = app.add_option("--bal", a->bal, "BAL problem file")->check(CLI::ExistingFile);
  auto* win = app.add_option("--window", a->windows, "Recorded VIO window(s) from sulvio run --record-windows (instead of --bal)")
                  ->check(CLI::ExistingFile)
                  ->excludes(bal);
  bal->excludes(win);
  app.add_option("--repeat", a->repeat, "--window: runs of each solver, alternating; the fastest is kept")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--threads", a->threads, "Thread counts to run (each solver gets the same)")->capture_default_str();
  app.add_option("--iterations", a->iterations,
                 "Exactly K LM iterations for every solver, no early stop (0: each runs to its own convergence "
                 "with the same tolerances)")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  app.add_option("--solvers", a->solvers, "Subset of sulvio ceres_autodiff ceres_analytic")
      ->check(CLI::IsMember({"sulvio", "ceres_autodiff", "ceres_analytic"}))
      ->capture_default_str();
  app.add_option("--window-solvers", a->window_solvers, "--window: subset of sulvio ceres_sparse_schur ceres_dense_schur (default all)")
      ->check(CLI::IsMember({"sulvio", "ceres_sparse_schur", "ceres_dense_schur"}));
  app.add_option("--linear", a->linear, "sulvio's reduced-system solver")
      ->check(CLI::IsMember({"auto", "dense", "cholmod"}))
      ->capture_default_str();
  app.add_option("--loss", a->loss, "Robust loss for every observation, the same in every solver")
      ->check(CLI::IsMember({"none", "huber", "cauchy"}))
      ->capture_default_str();
  app.add_option("--loss-scale", a->loss_scale, "Loss scale a [px]")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--json", a->json, "Write the results as JSON to this file");
  return [a, bal, win] {
    if (bal->count() == 0 && win->count() == 0) throw std::invalid_argument("bench-solver: give --bal FILE or --window FILE...");
    return run_bench(*a);
  };
}

}  // namespace sulvio::tools
