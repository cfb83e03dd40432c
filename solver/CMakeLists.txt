# solver: generic sparse nonlinear least squares. Sees only the abstract factor interface (core).
find_path(CHOLMOD_INCLUDE_DIR cholmod.h PATH_SUFFIXES suitesparse REQUIRED)
find_library(CHOLMOD_LIBRARY cholmod REQUIRED)
find_library(SUITESPARSE_CONFIG_LIBRARY suitesparseconfig REQUIRED)
find_package(Threads REQUIRED)

add_library(sulvio_solver
  src/values.cpp
  src/problem.cpp
  src/linear_system.cpp
  src/linear_system_covariance.cpp
  src/linear_system_schur.cpp
  src/linear_system_structure.cpp
  src/cholmod_backend.cpp
  src/solver.cpp
)
add_library(sulvio::solver ALIAS sulvio_solver)
target_include_directories(sulvio_solver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_include_directories(sulvio_solver SYSTEM PRIVATE ${CHOLMOD_INCLUDE_DIR})
target_link_libraries(sulvio_solver
  PUBLIC sulvio::core
  PRIVATE ${CHOLMOD_LIBRARY} ${SUITESPARSE_CONFIG_LIBRARY} Threads::Threads sulvio_warnings)
