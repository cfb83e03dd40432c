// Trajectory I/O: TUM and EuRoC csv, format detection, exact nanosecond round trips, bad input.
#include <filesystem>
#include <fstream>

#include "common/numeric.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/trajectory_io.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {
const fs::path kData = fs::path(SULVIO_DATA_DIR) / "euroc" / "V1_01_easy";
fs::path tmp(const std::string& name) {
  fs::create_directories(SULVIO_TEST_TMP);
  return fs::path(SULVIO_TEST_TMP) / name;
}
fs::path write(const std::string& name, const std::string& text) {
  const fs::path p = tmp(name);
  std::ofstream(p) << text;
  return p;
}
}  // namespace

TEST_CASE("Bundled EuRoC ground truth reads in all three formats", "[core][trajectory]") {
  const Trajectory tum = read_trajectory(kData / "groundtruth_official.txt");
  CHECK(detect_trajectory_format(kData / "groundtruth_official.txt") == TrajectoryFormat::kTum);
  CHECK(tum.size() == 28712);
  // First row: "1403715274.30214 0.878612 2.142470 ..." (OpenVINS kept 10 us).
  CHECK(tum.front().t_ns == 1403715274302140000LL);
  const Trajectory csv = read_trajectory(kData / "groundtruth_vicon2gt.csv");
  CHECK(detect_trajectory_format(kData / "groundtruth_vicon2gt.csv") == TrajectoryFormat::kEurocCsv);
  CHECK(csv.size() == 2895);
  CHECK(csv.front().t_ns == 1403715273262142976LL);
  CHECK(csv.front().T_w_b.translation().isApprox(Vec3(0.878895, 2.1834, 0.948427)));
  // ORB-SLAM3 writes ns stamps as "1403715274312143104.0000000000".
  const Trajectory cam = read_trajectory(kData / "groundtruth_cam0_orbslam3.csv");
  CHECK(cam.front().t_ns == 1403715274312143104LL);
}

TEST_CASE("TUM and EuRoC writers round-trip exactly", "[core][trajectory]") {
  Trajectory t;
  for (int i = 0; i < 50; ++i) {
    const Vec6 xi = (Vec6() << 0.1 * i, -0.2 * i, 3.0, 0.05 * i, -0.3, 0.01 * i).finished();
    t.push_back({1403715273262142976LL + i * 5'000'001LL, SE3::exp(xi)});
  }
  write_tum(tmp("rt.txt"), t);
  const Trajectory back = read_tum(tmp("rt.txt"));
  REQUIRE(back.size() == t.size());
  std::vector<GroundTruthState> gt;
  for (std::size_t i = 0; i < t.size(); ++i) {
    CHECK(back[i].t_ns == t[i].t_ns);  // nanosecond-exact through seconds text
    CHECK((back[i].T_w_b.translation() - t[i].T_w_b.translation()).norm() < 1e-8);
    CHECK((back[i].T_w_b.inverse() * t[i].T_w_b).log().norm() < 1e-8);
    gt.push_back({t[i].t_ns, t[i].T_w_b, Vec3(1, 2, 3), Vec3(1e-3, -2e-3, 3e-3), Vec3(0.1, 0.2, -0.3)});
  }
  write_euroc_groundtruth(tmp("rt.csv"), gt);
  const auto gback = read_euroc_groundtruth(tmp("rt.csv"));
  REQUIRE(gback.size() == gt.size());
  CHECK(gback[7].t_ns == gt[7].t_ns);
  CHECK(gback[7].b_g.isApprox(gt[7].b_g, 1e-8));
  CHECK(gback[7].v_w.isApprox(gt[7].v_w, 1e-8));
  CHECK(read_trajectory(tmp("rt.csv")).size() == gt.size());
}

TEST_CASE("Seconds parse exactly into nanoseconds", "[core][trajectory]") {
  const auto p = write("secs.txt", "0.000000001 0 0 0 0 0 0 1\n1403715273.262142976 0 0 0 0 0 0 1\n1403715273.3 0 0 0 0 0 0 1\n"
                                   "1403715273.3000000005 0 0 0 0 0 0 1\n");
  const Trajectory t = read_tum(p);
  CHECK(t[0].t_ns == 1);
  CHECK(t[1].t_ns == 1403715273262142976LL);
  CHECK(t[2].t_ns == 1403715273300000000LL);
  CHECK(t[3].t_ns == 1403715273300000001LL);
}

TEST_CASE("Trajectory bad input names the file and line", "[core][trajectory]") {
  CHECK_THROWS_WITH(read_trajectory(tmp("absent.txt")), Catch::Contains("absent.txt") && Catch::Contains("not found"));
  CHECK_THROWS_WITH(read_trajectory(write("empty.txt", "# only a header\n\n")), Catch::Contains("empty.txt") && Catch::Contains("no data rows"));
  CHECK_THROWS_WITH(read_tum(write("short.txt", "1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n")), Catch::Contains("short.txt:2") && Catch::Contains("8 fields"));
  CHECK_THROWS_WITH(read_tum(write("nan.txt", "1 0 0 0 0 0 0 1\n2 0 nan 0 0 0 0 1\n")), Catch::Contains("nan.txt:2") && Catch::Contains("NaN"));
  CHECK_THROWS_WITH(read_tum(write("unsorted.txt", "# h\n1 0 0 0 0 0 0 1\n3 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 1\n")),
                    Catch::Contains("unsorted.txt:4") && Catch::Contains("backwards"));
  CHECK_THROWS_WITH(read_tum(write("dup.txt", "1 0 0 0 0 0 0 1\n1.0 0 0 0 0 0 0 1\n")), Catch::Contains("dup.txt:2") && Catch::Contains("duplicate"));
  CHECK_THROWS_WITH(read_tum(write("quat.txt", "1 0 0 0 0 0 0 0.5\n")), Catch::Contains("quat.txt:1") && Catch::Contains("quaternion norm"));
  CHECK_THROWS_WITH(read_euroc_groundtruth(write("gt.csv", "#h\n100,0,0,0,1,0,0,0\n")), Catch::Contains("gt.csv:2") && Catch::Contains("17 fields"));
  CHECK_THROWS_WITH(read_trajectory(write("junk.txt", "hello world\n")), Catch::Contains("junk.txt:1") && Catch::Contains("unrecognised"));
  CHECK_THROWS_WITH(read_euroc_poses(write("ts.csv", "1e9x,0,0,0,1,0,0,0\n")), Catch::Contains("ts.csv:1") && Catch::Contains("malformed timestamp"));
}
