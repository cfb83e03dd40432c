# tools: executables only. spdlog sinks, CLI11 and configuration live here, nowhere below.
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)

add_executable(sulvio
  sulvio/main.cpp
  sulvio/cmd_eval.cpp
)
target_include_directories(sulvio PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(sulvio PRIVATE sulvio::core spdlog::spdlog CLI11::CLI11 sulvio_warnings)
