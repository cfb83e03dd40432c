# estimator: the tracking and mapping pipelines. The only layer that knows the factors, the solver,
# the frontend and the learners at once.
add_library(sulvio_estimator
  src/options.cpp
  src/imu_buffer.cpp
  src/keyframe_policy.cpp
  src/initializer.cpp
  src/window.cpp
  src/tracker.cpp
  src/vio.cpp
  src/window_record.cpp
)
add_library(sulvio::estimator ALIAS sulvio_estimator)
target_include_directories(sulvio_estimator PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
find_package(Threads REQUIRED)
target_link_libraries(sulvio_estimator
  PUBLIC sulvio::core sulvio::factors sulvio::solver sulvio::frontend sulvio::learning
  PRIVATE Threads::Threads sulvio_warnings)
