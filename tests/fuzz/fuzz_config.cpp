// The estimator's YAML config (every key of EstimatorOptions).
#include "fuzz_common.hpp"
#include "sulvio/config.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace sulvio;
  fuzz::expect_clean([&] { tools::load_config(fuzz::write_input("config.yaml", data, size)); });
  return 0;
}
