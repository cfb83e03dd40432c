// EuRoC ASL csv files: the IMU stream, and a dataset folder whose cam0/data.csv (or imu0/data.csv,
// chosen by the first byte) is the input while the rest is well formed.
#include <fstream>

#include "fuzz_common.hpp"
#include "sulvio/core/euroc.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace sulvio;
  fuzz::expect_clean([&] { read_euroc_imu(fuzz::write_input("imu.csv", data, size)); });
  if (size == 0) return 0;
  const std::filesystem::path root = fuzz::scratch() / "ds";
  const std::filesystem::path mav0 = root / "mav0";
  static const bool made = [&] {
    for (const char* c : {"cam0", "cam1"}) {
      std::filesystem::create_directories(mav0 / c / "data");
      std::ofstream(mav0 / c / "data.csv") << "#timestamp [ns],filename\n1403715273262142976,1403715273262142976.png\n";
    }
    std::filesystem::create_directories(mav0 / "imu0");
    return true;
  }();
  (void)made;
  const std::string which = data[0] % 3 == 0 ? "cam0" : data[0] % 3 == 1 ? "cam1" : "imu0";
  const std::string imu_ok =
      "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n"
      "1403715273262142976,0,0,0,0,0,9.81\n1403715273267142976,0,0,0,0,0,9.81\n";
  std::ofstream(mav0 / "imu0" / "data.csv") << imu_ok;
  fuzz::write_input("ds/mav0/" + which + "/data.csv", data + 1, size - 1);
  EurocOptions o;
  o.allow_missing_images = true;
  fuzz::expect_clean([&] { EurocDataset::open(root, o); });
  return 0;
}
