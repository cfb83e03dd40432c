# tools: executables only. spdlog sinks, CLI11 and configuration live here, nowhere below.
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)  # the --json outputs and summary.json
find_package(Ceres REQUIRED)

find_package(yaml-cpp REQUIRED)
find_package(Threads REQUIRED)

# The simulator (`sulvio simulate`): spline motion, IMU synthesis, scene, textures, rendering, ASL
# output and the truth API that tests and `sulvio track` score against.
add_library(sulvio_sim STATIC
  sim/imu_synthesis.cpp
  sim/texture.cpp
  sim/scene.cpp
  sim/renderer.cpp
  sim/simulation.cpp
)
target_include_directories(sulvio_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sulvio_sim PUBLIC sulvio::core sulvio::factors PRIVATE sulvio::frontend yaml-cpp Threads::Threads sulvio_warnings)
# Same seed, same bytes, also across machines that differ in FMA support (-march=native).
target_compile_options(sulvio_sim PRIVATE -ffp-contract=off)

# Ceres is for the benchmark comparison only: it is linked here and nowhere else.
add_library(sulvio_bench STATIC bench/bal_runs.cpp bench/vio_window.cpp bench/problem_runs.cpp)
target_include_directories(sulvio_bench PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sulvio_bench PUBLIC sulvio::core PRIVATE sulvio::solver sulvio::factors Ceres::ceres sulvio_warnings)

# The estimator's YAML config (every key of EstimatorOptions), shared by the CLI and its tests.
add_library(sulvio_config STATIC sulvio/config.cpp)
target_include_directories(sulvio_config PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sulvio_config PUBLIC sulvio::estimator PRIVATE yaml-cpp sulvio_warnings)

# `sulvio report`'s tables (grouping, means over seeds, changes against a baseline, Markdown), shared
# by the CLI and its tests.
add_library(sulvio_report STATIC sulvio/report_table.cpp)
target_include_directories(sulvio_report PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/sulvio)
target_link_libraries(sulvio_report PRIVATE sulvio_warnings)

add_executable(sulvio
  sulvio/main.cpp
  sulvio/cmd_batch.cpp
  sulvio/cmd_report.cpp
  sulvio/cmd_eval.cpp
  sulvio/cmd_bench_solver.cpp
  sulvio/cmd_bench_linear.cpp
  sulvio/cmd_bench_window.cpp
  sulvio/cmd_simulate.cpp
  sulvio/cmd_track.cpp
  sulvio/cmd_imu_check.cpp
  sulvio/cmd_run.cpp
  sulvio/learner_truth.cpp
)
target_include_directories(sulvio PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
# Where `sulvio batch` finds the bundled calibration and git, and `sulvio report` its plotting script.
target_compile_definitions(sulvio PRIVATE SULVIO_SOURCE_DIR="${PROJECT_SOURCE_DIR}" SULVIO_TOOLS_DIR="${CMAKE_CURRENT_SOURCE_DIR}")
target_link_libraries(sulvio PRIVATE sulvio_report sulvio::core sulvio::factors sulvio::frontend sulvio::estimator sulvio_config sulvio_sim sulvio_bench spdlog::spdlog
                                     CLI11::CLI11 nlohmann_json::nlohmann_json Threads::Threads sulvio_warnings)
