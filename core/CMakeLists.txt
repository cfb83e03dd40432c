# core: Lie groups, cameras, time, sensor types, dataset and trajectory I/O, evaluation metrics.
# Public dependency: Eigen only. yaml-cpp is an implementation detail of the calibration loaders.
add_library(sulvio_core
  src/camera.cpp
  src/calibration_io.cpp
  src/csv.cpp
  src/euroc.cpp
  src/trajectory_io.cpp
  src/alignment.cpp
  src/metrics.cpp
  src/bal.cpp
  src/spline.cpp
  src/quality.cpp
  src/geometry.cpp
)
add_library(sulvio::core ALIAS sulvio_core)
target_include_directories(sulvio_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(sulvio_core
  PUBLIC Eigen3::Eigen
  PRIVATE yaml-cpp sulvio_warnings)
