cmake_minimum_required(VERSION 3.25)
project(sulvio VERSION 0.1.0 LANGUAGES CXX)

# Release unless the caller says otherwise: the solver and the simulator are unusable at -O0.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(SULVIO_BUILD_TESTS "Build the Catch2 test suite" ON)
option(SULVIO_WERROR "Treat warnings as errors" OFF)
option(SULVIO_NATIVE "Optimize for the build machine's CPU (-march=native)" ON)
option(SULVIO_FUZZ "Build the libFuzzer targets of tests/fuzz (clang; scripts/fuzz)" OFF)

# One warning set for every target of the project (not for third-party headers, which come in as SYSTEM).
add_library(sulvio_warnings INTERFACE)
target_compile_options(sulvio_warnings INTERFACE -Wall -Wextra -Wpedantic $<$<CXX_COMPILER_ID:GNU>:-Wshadow=local>)
if(SULVIO_NATIVE)
  # Eigen's fixed-size kernels (Schur complement, Jacobians) vectorize with AVX2/FMA only when told.
  # AVX-512 is left out: GCC 12 warns inside its own intrinsics headers, and 256-bit is not slower here.
  add_compile_options(-march=native -mno-avx512f)
endif()
if(SULVIO_WERROR)
  target_compile_options(sulvio_warnings INTERFACE -Werror)
endif()

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)

# Layers, bottom up. Each folder is one library; the allowed dependencies are the link lines
# (see docs/architecture.md and the layering table in the style guide).
add_subdirectory(core)
add_subdirectory(factors)
add_subdirectory(solver)
add_subdirectory(frontend)
add_subdirectory(learning)
add_subdirectory(estimator)
add_subdirectory(tools)

if(SULVIO_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SULVIO_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
