# learning: uncertainty models. They know measurements and states (core), not the solver, the
# factors or the frontend.
add_library(sulvio_learning
  src/binned.cpp
  src/geometric.cpp
  src/learner.cpp
  src/multiview.cpp
  src/pixel_covariance.cpp
  src/registry.cpp
  src/uniform.cpp
)
add_library(sulvio::learning ALIAS sulvio_learning)
target_include_directories(sulvio_learning PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(sulvio_learning PUBLIC sulvio::core PRIVATE sulvio_warnings)
