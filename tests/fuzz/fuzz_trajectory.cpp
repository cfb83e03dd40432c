// TUM and EuRoC-csv trajectories and EuRoC ground truth (read_trajectory detects the format).
#include "fuzz_common.hpp"
#include "sulvio/core/trajectory_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace sulvio;
  const auto txt = fuzz::write_input("traj.txt", data, size);
  const auto csv = fuzz::write_input("traj.csv", data, size);
  fuzz::expect_clean([&] { read_trajectory(txt); });
  fuzz::expect_clean([&] { read_trajectory(csv); });
  fuzz::expect_clean([&] { read_euroc_groundtruth(csv); });
  return 0;
}
