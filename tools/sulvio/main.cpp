// sulvio: command line for the stereo VIO research platform. Subcommands live in cmd_*.cpp.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <alloca.h>

#include <CLI/CLI.hpp>
#include <cstdint>
#include <exception>
#include <map>
#include <string>
#include <vector>

#include "sulvio/commands.hpp"

namespace {
[[gnu::noinline]] int sulvio_main(int argc, char** argv);
std::vector<std::string> g_command_line;
}  // namespace

const std::vector<std::string>& sulvio::tools::command_line() { return g_command_line; }

// --deterministic promises the same bytes from the same input in every process. ASLR starts the
// stack at a random multiple of 16 bytes, and Eigen peels its vectorized loops (AVX: 32 bytes) by
// each operand's address, so a fixed-size object on the stack could take another summation order in
// another process (the 9th digit of a pose, 2 runs in 3). Padding the stack to a multiple of 64
// before anything runs makes every stack address the same modulo 64 in every process.
int main(int argc, char** argv) {
  const auto sp = reinterpret_cast<std::uintptr_t>(__builtin_frame_address(0));
  volatile char* pad = static_cast<char*>(alloca(64 + sp % 64));
  pad[0] = 0;
  return sulvio_main(argc, argv);
}

namespace {
int sulvio_main(int argc, char** argv) {
  CLI::App app{"sulvio: stereo visual-inertial odometry with learned measurement uncertainty"};
  app.require_subcommand(1);
  app.set_help_all_flag("--help-all", "Print help for every subcommand");
  int verbose = 0;
  bool quiet = false;
  app.add_flag("-v,--verbose", verbose, "More log output (-vv for trace)");
  app.add_flag("-q,--quiet", quiet, "Only warnings and errors");

  std::map<const CLI::App*, sulvio::tools::Action> actions;
  auto add = [&](const char* name, const char* help, auto reg) {
    CLI::App* sub = app.add_subcommand(name, help);
    actions[sub] = reg(*sub);
  };
  add("run", "Run the stereo VIO over an EuRoC folder (trajectory, keyframes, per-frame timing, evaluation against ground truth)",
      sulvio::tools::register_run);
  add("eval", "Evaluate an estimated trajectory against ground truth (ATE, frame-to-frame RPE, RPE)",
      sulvio::tools::register_eval);
  add("simulate", "Render an EuRoC-format stereo-inertial sequence from a real trajectory and calibration",
      sulvio::tools::register_simulate);
  add("track", "Run the stereo frontend alone over an EuRoC folder (statistics; errors against truth on simulated folders)",
      sulvio::tools::register_track);
  add("imu-check", "Check the IMU factor against an IMU stream and ground truth: whitened residuals, fitted error model",
      sulvio::tools::register_imu_check);
  add("bench-solver", "Benchmark the solver against Ceres on a BAL problem (same start, constants, iterations)",
      sulvio::tools::register_bench_solver);
  add("bench-linear", "Measure dense Cholesky against CHOLMOD on BA reduced systems (sets the automatic choice)",
      sulvio::tools::register_bench_linear);
  add("bench-window", "Benchmark the solver against Ceres on a VIO window (IMU, stereo reprojection, priors)",
      sulvio::tools::register_bench_window);

  add("batch", "Run sequences x learners x seeds as separate `sulvio run` processes, J at a time (resumable; --emit-jobs for GNU parallel or Slurm)",
      sulvio::tools::register_batch);
  add("report", "Merge `sulvio run` results into report.md, results.csv, results.json and plots (the paper's Table 1, ATE, RPE, timing)",
      sulvio::tools::register_report);

  g_command_line.assign(argv, argv + argc);
  CLI11_PARSE(app, argc, argv);

  // Logs go to stderr so that tables on stdout stay machine-readable.
  auto logger = spdlog::stderr_color_mt("sulvio");
  spdlog::set_default_logger(logger);
  spdlog::set_pattern("[%^%l%$] %v");
  spdlog::set_level(quiet ? spdlog::level::warn
                          : verbose >= 2 ? spdlog::level::trace
                          : verbose == 1 ? spdlog::level::debug
                                         : spdlog::level::info);
  try {
    for (const CLI::App* sub : app.get_subcommands()) return actions.at(sub)();
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  return 0;
}

}  // namespace
