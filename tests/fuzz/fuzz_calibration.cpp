// sensor.yaml (camera and IMU) and Kalibr's camchain.yaml.
#include "fuzz_common.hpp"
#include "sulvio/core/calibration.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace sulvio;
  const auto p = fuzz::write_input("sensor.yaml", data, size);
  fuzz::expect_clean([&] { load_euroc_camera(p, "cam0"); });
  fuzz::expect_clean([&] { load_euroc_imu(p); });
  fuzz::expect_clean([&] { load_kalibr_camchain(p); });
  return 0;
}
