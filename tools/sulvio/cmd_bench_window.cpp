// sulvio bench-window: sulvio against Ceres on a VIO window (IMU + stereo reprojection + priors) built
// from the same factor objects, with the same start, LM constants and iteration count.
#include <spdlog/spdlog.h>

#include <cstdio>
#include <fstream>
#include <memory>

#include "bench/vio_window.hpp"
#include "common/json_io.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio::tools {
namespace {

using nlohmann::ordered_json;

struct WindowArgs {
  VioWindowOptions window;
  std::vector<int> threads = {1};
  int iterations = 10;
  std::string json;
};

int run_bench_window(const WindowArgs& a) {
  std::printf("bench-window: %d keyframes every %.2f s, %d landmarks requested, pixel sigma %.2f px\n\n", a.window.keyframes,
              a.window.keyframe_dt_s, a.window.landmarks, a.window.pixel_sigma);
  std::printf("  %-15s %3s %5s %17s %17s %10s %9s\n", "solver", "thr", "iter", "initial cost", "final cost", "ms/iter", "vs ceres");
  ordered_json runs = ordered_json::array();
  for (int t : a.threads) {
    BalRunOptions o;
    o.threads = t;
    o.iterations = a.iterations;
    const VioWindowRuns r = run_vio_window(a.window, o);
    if (t == a.threads.front()) {
      spdlog::info("window: {} keyframes, {} landmarks, {} observations", r.keyframes, r.landmarks, r.observations);
    }
    for (const BalRun* run : {&r.sulvio, &r.ceres}) {
      std::printf("  %-15s %3d %5d %17.10e %17.10e %10.3f %9.3f  %s\n", run->solver.c_str(), t, run->iterations,
                  run->initial_cost, run->final_cost, 1e3 * run->per_iteration_s, run->per_iteration_s / r.ceres.per_iteration_s,
                  run->termination.c_str());
      runs.push_back({{"solver", run->solver},
                      {"threads", t},
                      {"keyframes", r.keyframes},
                      {"landmarks", r.landmarks},
                      {"observations", r.observations},
                      {"iterations", run->iterations},
                      {"initial_cost", run->initial_cost},
                      {"final_cost", run->final_cost},
                      {"total_s", run->total_s},
                      {"per_iteration_s", run->per_iteration_s},
                      {"phases", ordered_json(run->phases)}});
    }
    std::printf("  final cost relative difference (%d thr): %.3e\n", t,
                std::abs(r.sulvio.final_cost - r.ceres.final_cost) / r.ceres.final_cost);
    std::printf("  sulvio set-up %.3f ms; the same Solver again: set-up %.3f ms, %d iterations in %.3f ms\n", 1e3 * r.sulvio.phases.at("setup"),
                1e3 * r.resolve_setup_s, r.resolve_iterations, 1e3 * r.resolve_total_s);
    std::printf("  after removing one factor (new structure): set-up %.3f ms\n", 1e3 * r.new_structure_setup_s);
    std::printf("  pose-only tracking problem (%d reprojections, Huber, build + solve): %.3f ms, of which set-up %.3f ms\n",
                r.pose_only_factors, 1e3 * r.pose_only_s, 1e3 * r.pose_only_setup_s);
    runs.push_back({{"solver", "sulvio_resolve"},
                    {"threads", t},
                    {"setup_first_s", r.sulvio.phases.at("setup")},
                    {"setup_s", r.resolve_setup_s},
                    {"total_s", r.resolve_total_s},
                    {"iterations", r.resolve_iterations},
                    {"new_structure_setup_s", r.new_structure_setup_s},
                    {"pose_only_solve_s", r.pose_only_s},
                    {"pose_only_setup_s", r.pose_only_setup_s},
                    {"pose_only_factors", r.pose_only_factors}});
  }
  if (!a.json.empty()) {
    ordered_json j;
    j["runs"] = runs;
    write_json_file(a.json, j);
    spdlog::info("wrote {}", a.json);
  }
  return 0;
}

}  // namespace

Action register_bench_window(CLI::App& app) {
  auto a = std::make_shared<WindowArgs>();
  app.add_option("--calib", a->window.calibration, "EuRoC mav0 folder with cam0, cam1, imu0 sensor.yaml")
      ->required()
      ->check(CLI::ExistingDirectory);
  app.add_option("--keyframes", a->window.keyframes, "Keyframes in the window")->check(CLI::Range(2, 1000))->capture_default_str();
  app.add_option("--keyframe-dt", a->window.keyframe_dt_s, "Time between keyframes [s]")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--landmarks", a->window.landmarks, "Landmarks to draw (those seen fewer than 3 times are dropped)")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--pixel-sigma", a->window.pixel_sigma, "Mean pixel noise [px]")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--seed", a->window.seed, "Random seed")->capture_default_str();
  app.add_option("--threads", a->threads, "Thread counts")->capture_default_str();
  app.add_option("--iterations", a->iterations, "Exactly K LM iterations (0: to convergence)")->check(CLI::NonNegativeNumber)->capture_default_str();
  app.add_option("--json", a->json, "Write the results as JSON to this file");
  return [a] { return run_bench_window(*a); };
}

}  // namespace sulvio::tools
