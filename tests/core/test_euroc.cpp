// EuRoC ASL reader on small folders written by the test: the layout, stereo association, and every
// kind of bad input with the file and line it must name.
#include <filesystem>
#include <fstream>

#include "common/numeric.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/io_error.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {
const fs::path kCalib = fs::path(SULVIO_DATA_DIR) / "euroc" / "calibration" / "mav0";

/// An ASL folder with n stereo frames at 20 Hz and IMU at 200 Hz (image files are empty: the reader
/// checks existence only). Returns the dataset root.
struct FakeEuroc {
  fs::path root;
  explicit FakeEuroc(const std::string& name, int frames = 5) : root(fs::path(SULVIO_TEST_TMP) / name) {
    fs::remove_all(root);
    for (const char* cam : {"cam0", "cam1"}) {
      fs::create_directories(root / "mav0" / cam / "data");
      fs::copy_file(kCalib / cam / "sensor.yaml", root / "mav0" / cam / "sensor.yaml");
      std::ofstream csv(root / "mav0" / cam / "data.csv");
      csv << "#timestamp [ns],filename\r\n";  // real EuRoC files use CRLF
      for (int i = 0; i < frames; ++i) {
        const int64_t t = t0 + i * 50'000'000LL;
        csv << t << "," << t << ".png\r\n";
        std::ofstream(root / "mav0" / cam / "data" / (std::to_string(t) + ".png"));
      }
    }
    fs::create_directories(root / "mav0/imu0");
    fs::copy_file(kCalib / "imu0/sensor.yaml", root / "mav0/imu0/sensor.yaml");
    write_imu({});
  }
  static constexpr int64_t t0 = 1403715273262142976LL;
  /// IMU rows at 200 Hz over the frames; skip lists indices to leave out (gaps); bad_row replaces one.
  void write_imu(const std::vector<int>& skip, int bad_index = -1, const std::string& bad_row = "") {
    std::ofstream csv(root / "mav0/imu0/data.csv");
    csv << "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],"
           "a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n";
    for (int i = 0; i < 60; ++i) {
      if (std::find(skip.begin(), skip.end(), i) != skip.end()) continue;
      if (i == bad_index) {
        csv << bad_row << "\n";
        continue;
      }
      csv << t0 + i * 5'000'000LL << ",-0.0991,0.1390,0.0237,9.0274,0.1953,-2.7546\n";
    }
  }
  void rewrite_cam_csv(const std::string& cam, const std::string& text) { std::ofstream(root / "mav0" / cam / "data.csv") << text; }
};

std::string stamp(int i) { return std::to_string(FakeEuroc::t0 + i * 50'000'000LL); }
}  // namespace

TEST_CASE("EuRoC reader: a well-formed folder", "[core][euroc]") {
  FakeEuroc f("euroc_ok");
  const EurocDataset ds = EurocDataset::open(f.root);
  CHECK(ds.stereo_frames().size() == 5);
  CHECK(ds.unmatched_cam0().empty());
  CHECK(ds.imu().size() == 60);
  CHECK(ds.imu_gap_count() == 0);
  CHECK(ds.warnings().empty());
  CHECK_FALSE(ds.has_groundtruth());
  CHECK(ds.stereo_frames()[2].cam1.path == f.root / "mav0/cam1/data" / (stamp(2) + ".png"));
  CHECK(ds.imu()[1].gyro_rad_s.isApprox(Vec3(-0.0991, 0.1390, 0.0237)));
  // The IMU covering [frame 0, frame 1]: 11 samples at 200 Hz, both ends on a sample stamp; between
  // stamps, the samples either side are included.
  const int64_t f0 = ds.stereo_frames()[0].t_ns, f1 = ds.stereo_frames()[1].t_ns;
  CHECK(ds.imu_between(f0, f1).size() == 11);
  CHECK(ds.imu_between(f0, f1).front().t_ns == f0);
  CHECK(ds.imu_between(f0, f1).back().t_ns == f1);
  const auto mid = ds.imu_between(f0 + 1'000'000, f1 - 1'000'000);
  CHECK(mid.size() == 11);
  CHECK(mid.front().t_ns < f0 + 1'000'000);
  CHECK(mid.back().t_ns > f1 - 1'000'000);
  // The mav0 folder itself is accepted too.
  CHECK(EurocDataset::open(f.root / "mav0").stereo_frames().size() == 5);
  CHECK(ds.cam1().name == "cam1");
}

TEST_CASE("EuRoC reader: stereo pairs are matched by timestamp, leftovers reported", "[core][euroc]") {
  FakeEuroc f("euroc_unmatched");
  // cam1 lacks frame 1 and has one extra frame between 2 and 3.
  std::string csv = "#timestamp [ns],filename\n";
  for (int i : {0, 2, 3, 4}) csv += stamp(i) + "," + stamp(i) + ".png\n";
  const std::string extra = std::to_string(FakeEuroc::t0 + 2 * 50'000'000LL + 25'000'000LL);
  std::ofstream(f.root / "mav0/cam1/data" / (extra + ".png"));
  csv.insert(csv.find(stamp(3)), extra + "," + extra + ".png\n");
  f.rewrite_cam_csv("cam1", csv);
  const EurocDataset ds = EurocDataset::open(f.root);
  CHECK(ds.stereo_frames().size() == 4);
  REQUIRE(ds.unmatched_cam0().size() == 1);
  CHECK(ds.unmatched_cam0()[0].t_ns == FakeEuroc::t0 + 50'000'000LL);
  CHECK(ds.unmatched_cam0()[0].csv_line == 3);
  REQUIRE(ds.unmatched_cam1().size() == 1);
  CHECK(ds.unmatched_cam1()[0].csv_line == 4);
  REQUIRE(ds.warnings().size() == 2);
  CHECK_THAT(ds.warnings()[0].str(), Catch::Contains("cam0/data.csv:3") && Catch::Contains("no cam1 partner"));
}

TEST_CASE("EuRoC reader: bad input names the file and line", "[core][euroc]") {
  SECTION("missing folder") {
    CHECK_THROWS_WITH(EurocDataset::open(fs::path(SULVIO_TEST_TMP) / "no_such_dataset"), Catch::Contains("no_such_dataset") && Catch::Contains("not found"));
    FakeEuroc f("euroc_no_imu");
    fs::remove_all(f.root / "mav0/imu0");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("imu0") && Catch::Contains("folder not found"));
  }
  SECTION("missing csv or yaml") {
    FakeEuroc f("euroc_no_csv");
    fs::remove(f.root / "mav0/cam1/data.csv");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("cam1/data.csv") && Catch::Contains("not found"));
    FakeEuroc g("euroc_no_yaml");
    fs::remove(g.root / "mav0/imu0/sensor.yaml");
    CHECK_THROWS_WITH(EurocDataset::open(g.root), Catch::Contains("imu0/sensor.yaml") && Catch::Contains("not found"));
  }
  SECTION("listed image absent") {
    FakeEuroc f("euroc_missing_image");
    fs::remove(f.root / "mav0/cam0/data" / (stamp(3) + ".png"));
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("cam0/data.csv:5") && Catch::Contains(stamp(3) + ".png"));
    EurocOptions lenient;
    lenient.allow_missing_images = true;
    const EurocDataset ds = EurocDataset::open(f.root, lenient);
    CHECK(ds.stereo_frames().size() == 4);
    CHECK(ds.unmatched_cam1().size() == 1);
  }
  SECTION("malformed row") {
    FakeEuroc f("euroc_bad_row");
    f.rewrite_cam_csv("cam0", "#t,f\n" + stamp(0) + "," + stamp(0) + ".png\n" + stamp(1) + "\n");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("cam0/data.csv:3") && Catch::Contains("expected 2 fields"));
    f.rewrite_cam_csv("cam0", "#t,f\n12x4," + stamp(0) + ".png\n");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("cam0/data.csv:2") && Catch::Contains("malformed timestamp"));
  }
  SECTION("duplicate and backwards timestamps") {
    FakeEuroc f("euroc_dup");
    f.rewrite_cam_csv("cam1", "#t,f\n" + stamp(0) + "," + stamp(0) + ".png\n" + stamp(0) + "," + stamp(0) + ".png\n");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("cam1/data.csv:3") && Catch::Contains("duplicate timestamp"));
    f.rewrite_cam_csv("cam1", "#t,f\n" + stamp(1) + "," + stamp(1) + ".png\n" + stamp(0) + "," + stamp(0) + ".png\n");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("cam1/data.csv:3") && Catch::Contains("goes backwards"));
    f.rewrite_cam_csv("cam1", "#t,f\n" + stamp(0) + "," + stamp(0) + ".png\n");
    f.write_imu({}, 7, std::to_string(FakeEuroc::t0) + ",0,0,0,0,0,9.81");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("imu0/data.csv:9") && Catch::Contains("goes backwards"));
  }
  SECTION("duplicate and backwards timestamps dropped with a warning when asked") {
    FakeEuroc f("euroc_dup_dropped");
    // cam0: frame 2 listed twice, frames 3 and 4 swapped; the IMU's row 7 goes back to t0.
    std::string rows = "#t,f\n";
    for (int i : {0, 1, 2, 2, 4, 3}) rows += stamp(i) + "," + stamp(i) + ".png\n";
    f.rewrite_cam_csv("cam0", rows);
    f.write_imu({}, 7, std::to_string(FakeEuroc::t0) + ",0,0,0,0,0,9.81");
    EurocOptions o;
    o.drop_unsorted_rows = true;
    const EurocDataset ds = EurocDataset::open(f.root, o);
    CHECK(ds.stereo_frames().size() == 4);  // frame 4 (before 3) is dropped, its cam1 image left alone
    CHECK(ds.unmatched_cam1().size() == 1);
    CHECK(ds.imu().size() == 59);
    std::string all;
    for (const auto& w : ds.warnings()) all += w.str() + "\n";
    INFO(all);
    CHECK_THAT(all, Catch::Contains("cam0/data.csv:5: duplicate timestamp " + stamp(2) + " (also on line 4)"));
    CHECK_THAT(all, Catch::Contains("cam0/data.csv:6: timestamp " + stamp(4) + " is after the next row's (line 7 has " + stamp(3) + ")"));
    CHECK_THAT(all, Catch::Contains("imu0/data.csv:9: timestamp " + std::to_string(FakeEuroc::t0) + " goes backwards"));
    CHECK_THAT(all, Catch::Contains("sample dropped"));
    // One stamp far ahead (a typo) costs that row only, not the rows after it.
    rows = "#t,f\n";
    for (int i : {0, 1, 900, 2, 3, 4}) rows += stamp(i) + "," + stamp(i < 900 ? i : 2) + ".png\n";
    f.rewrite_cam_csv("cam0", rows);
    const EurocDataset typo = EurocDataset::open(f.root, o);
    CHECK(typo.stereo_frames().size() == 5);
  }
  SECTION("NaN and inf") {
    FakeEuroc f("euroc_nan");
    f.write_imu({}, 4, std::to_string(FakeEuroc::t0 + 4 * 5'000'000LL) + ",0,nan,0,0,0,9.81");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("imu0/data.csv:6") && Catch::Contains("NaN or inf"));
    f.write_imu({}, 4, std::to_string(FakeEuroc::t0 + 4 * 5'000'000LL) + ",0,0,0,0,-inf,9.81");
    CHECK_THROWS_WITH(EurocDataset::open(f.root), Catch::Contains("imu0/data.csv:6"));
  }
}

TEST_CASE("EuRoC reader: IMU gaps longer than 3 periods are counted and warned", "[core][euroc]") {
  FakeEuroc f("euroc_gaps");
  // Missing 2 samples = a 3-period gap: not reported. Missing 3 = 4 periods: reported. Twice.
  f.write_imu({10, 11, 20, 21, 22, 40, 41, 42, 43});
  const EurocDataset ds = EurocDataset::open(f.root);
  CHECK(ds.imu_gap_count() == 2);
  REQUIRE(ds.warnings().size() == 3);
  CHECK_THAT(ds.warnings()[0].str(), Catch::Contains("imu0/data.csv") && Catch::Contains("20.0 ms"));
  CHECK_THAT(ds.warnings().back().str(), Catch::Contains("2 IMU gap(s)"));
}
