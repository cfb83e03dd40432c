// Subcommands of the sulvio CLI. Each registers its options on the app and returns the action to run.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>

namespace sulvio::tools {

/// An action returns the process exit code.
using Action = std::function<int()>;

Action register_eval(CLI::App& app);
Action register_bench_solver(CLI::App& app);
Action register_bench_linear(CLI::App& app);
Action register_bench_window(CLI::App& app);
Action register_simulate(CLI::App& app);
Action register_track(CLI::App& app);
Action register_imu_check(CLI::App& app);
Action register_run(CLI::App& app);

}  // namespace sulvio::tools
