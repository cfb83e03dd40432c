// BAL bundle-adjustment problems.
#include "fuzz_common.hpp"
#include "sulvio/core/bal.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace sulvio;
  fuzz::expect_clean([&] { read_bal(fuzz::write_input("problem.txt", data, size)); });
  return 0;
}
