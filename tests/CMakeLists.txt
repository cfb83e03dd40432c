find_package(Catch2 2 REQUIRED)
include(Catch)

# One test binary per layer; tests/ mirrors the source folders.
add_library(sulvio_test_main STATIC common/catch_main.cpp)
target_link_libraries(sulvio_test_main PUBLIC Catch2::Catch2 Eigen3::Eigen)
target_include_directories(sulvio_test_main PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

add_executable(test_core
  core/test_lie.cpp
  core/test_camera.cpp
  core/test_euroc.cpp
  core/test_trajectory.cpp
  core/test_metrics.cpp
  core/test_bal.cpp
  core/test_spline.cpp
  core/test_geometry.cpp
)
target_link_libraries(test_core PRIVATE sulvio::core sulvio_test_main sulvio_warnings)
target_compile_definitions(test_core PRIVATE
  SULVIO_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  SULVIO_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp")
catch_discover_tests(test_core)

add_executable(test_factors factors/test_snavely.cpp factors/test_imu.cpp factors/test_imu_consistency.cpp factors/test_reprojection.cpp factors/test_marginalization.cpp)
target_link_libraries(test_factors PRIVATE sulvio::factors sulvio::solver sulvio_test_main sulvio_warnings)
target_compile_definitions(test_factors PRIVATE SULVIO_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
catch_discover_tests(test_factors)

add_executable(test_frontend frontend/test_image_stream.cpp frontend/test_stereo_frontend.cpp)
# The simulator (tools/sim) gives the frontend's tests a sequence with known truth.
target_link_libraries(test_frontend PRIVATE sulvio::frontend sulvio_sim sulvio_test_main sulvio_warnings)
# The patch aligner is internal to the frontend; its test checks it directly.
target_include_directories(test_frontend PRIVATE ${PROJECT_SOURCE_DIR}/frontend/src)
# OpenCV's decoder is the reference for the fast PNG decoder.
find_package(OpenCV 4 REQUIRED COMPONENTS core imgcodecs)
target_include_directories(test_frontend SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(test_frontend PRIVATE opencv_imgcodecs opencv_core)
target_compile_definitions(test_frontend PRIVATE
  SULVIO_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  SULVIO_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp")
catch_discover_tests(test_frontend)

add_executable(test_solver solver/test_solver.cpp)
# The Schur test checks the internal linear system directly against a dense reference.
target_include_directories(test_solver PRIVATE ${PROJECT_SOURCE_DIR}/solver/src)
target_link_libraries(test_solver PRIVATE sulvio::solver sulvio::factors sulvio_test_main sulvio_warnings)
catch_discover_tests(test_solver)

add_executable(test_tools tools/test_imu_synthesis.cpp tools/test_simulation.cpp tools/test_textures.cpp tools/test_stereo_brightness.cpp)
target_link_libraries(test_tools PRIVATE sulvio_sim sulvio::frontend sulvio_test_main sulvio_warnings)
target_compile_definitions(test_tools PRIVATE
  SULVIO_DATA_DIR="${PROJECT_SOURCE_DIR}/data"
  SULVIO_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp")
catch_discover_tests(test_tools)

add_subdirectory(tools)

add_executable(test_learning learning/test_learning.cpp learning/test_learners.cpp)
target_link_libraries(test_learning PRIVATE sulvio::learning sulvio_test_main sulvio_warnings)
catch_discover_tests(test_learning)

add_executable(test_config tools/test_config.cpp)
target_link_libraries(test_config PRIVATE sulvio_config sulvio_test_main sulvio_warnings)
target_compile_definitions(test_config PRIVATE SULVIO_DATA_DIR="${PROJECT_SOURCE_DIR}/data")
catch_discover_tests(test_config)

add_executable(test_report tools/test_report.cpp)
target_link_libraries(test_report PRIVATE sulvio_report sulvio_test_main sulvio_warnings)
catch_discover_tests(test_report)

add_executable(test_estimator estimator/test_estimator.cpp estimator/test_vio.cpp estimator/test_window_record.cpp)
# The simulator gives the estimator's tests sequences with known truth.
target_link_libraries(test_estimator PRIVATE sulvio::estimator sulvio_sim sulvio_test_main sulvio_warnings)
target_compile_definitions(test_estimator PRIVATE SULVIO_DATA_DIR="${PROJECT_SOURCE_DIR}/data" SULVIO_TEST_TMP="${CMAKE_CURRENT_BINARY_DIR}/tmp")
catch_discover_tests(test_estimator)
# Each test case is one ctest entry that runs it: a ';' in a name splits it into entries that run nothing.
find_program(SULVIO_TESTS_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
add_test(NAME tests.names_run_in_ctest
         COMMAND ${SULVIO_TESTS_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_test_names.py
                 $<TARGET_FILE:test_core> $<TARGET_FILE:test_factors> $<TARGET_FILE:test_frontend> $<TARGET_FILE:test_solver>
                 $<TARGET_FILE:test_tools> $<TARGET_FILE:test_learning> $<TARGET_FILE:test_config> $<TARGET_FILE:test_report>
                 $<TARGET_FILE:test_estimator>)
