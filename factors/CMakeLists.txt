# factors: residuals with analytic Jacobians. Knows core only: not the solver, not the learners.
add_library(sulvio_factors
  src/snavely.cpp
  src/imu_preintegration.cpp
  src/imu_factor.cpp
  src/imu_consistency.cpp
  src/priors.cpp
  src/reprojection.cpp
  src/marginalization.cpp
)
add_library(sulvio::factors ALIAS sulvio_factors)
target_include_directories(sulvio_factors PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(sulvio_factors PUBLIC sulvio::core PRIVATE sulvio_warnings)
