# libFuzzer targets for every parser (scripts/fuzz builds them with clang into build-fuzz/ and runs
# each for a bounded time). The whole build then carries -fsanitize=fuzzer-no-link,address,undefined
# (set by the script); only these executables link libFuzzer's main.
foreach(target trajectory euroc calibration bal config window)
  add_executable(fuzz_${target} fuzz_${target}.cpp)
  target_link_libraries(fuzz_${target} PRIVATE sulvio::core -fsanitize=fuzzer)
endforeach()
target_link_libraries(fuzz_config PRIVATE sulvio_config)
target_link_libraries(fuzz_window PRIVATE sulvio::estimator)
