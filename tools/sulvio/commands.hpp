// Subcommands of the sulvio CLI. Each registers its options on the app and returns the action to run.
#pragma once

#include <CLI/CLI.hpp>
#include <functional>
#include <string>
#include <vector>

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
Action register_batch(CLI::App& app);
Action register_report(CLI::App& app);

/// The process's command line as given (set by main before any action runs), for records.
const std::vector<std::string>& command_line();

}  // namespace sulvio::tools
