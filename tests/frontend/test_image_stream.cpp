// Lazy stereo image stream on 3 real EuRoC V1_01 frames (Kimera's excerpt, losslessly re-compressed),
// and recovery from a corrupt or missing image.
#include <filesystem>
#include <fstream>

#include "common/numeric.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/frontend/image_stream.hpp"

#include <opencv2/imgcodecs.hpp>

using namespace sulvio;
namespace fs = std::filesystem;

namespace {
const fs::path kMicro = fs::path(SULVIO_DATA_DIR) / "euroc" / "V1_01_micro";

double mean(const GrayImage& g) {
  double s = 0.0;
  for (auto p : g.pixels) s += p;
  return s / static_cast<double>(g.pixels.size());
}
}  // namespace

TEST_CASE("Real EuRoC frames stream lazily as stereo pairs", "[frontend][io]") {
  const EurocDataset ds = EurocDataset::open(kMicro);
  REQUIRE(ds.stereo_frames().size() == 3);
  StereoImageStream stream(ds);
  StereoImages im;
  std::size_t n = 0;
  while (stream.next(&im)) {
    CHECK(im.index == n++);
    CHECK(im.cam0.width == 752);
    CHECK(im.cam0.height == 480);
    CHECK(im.cam1.width == 752);
    // A real indoor image: neither black nor saturated, with texture.
    CHECK(mean(im.cam0) > 20.0);
    CHECK(mean(im.cam0) < 230.0);
    const auto [lo, hi] = std::minmax_element(im.cam0.pixels.begin(), im.cam0.pixels.end());
    CHECK(*hi - *lo > 100);
  }
  CHECK(n == 3);
  stream.seek(1);
  REQUIRE(stream.next(&im));
  CHECK(im.t_ns == ds.stereo_frames()[1].t_ns);
}

TEST_CASE("A corrupt or missing image names the file and line, and the stream goes on", "[frontend][io]") {
  const fs::path root = fs::path(SULVIO_TEST_TMP) / "micro_corrupt";
  fs::remove_all(root);
  fs::create_directories(root);
  fs::copy(kMicro, root, fs::copy_options::recursive);
  const EurocDataset ds = EurocDataset::open(root);
  // Truncate frame 1 of cam0 to 100 bytes.
  const fs::path bad = ds.stereo_frames()[1].cam0.path;
  fs::resize_file(bad, 100);
  StereoImageStream stream(ds);
  StereoImages im;
  REQUIRE(stream.next(&im));
  CHECK_THROWS_WITH(stream.next(&im), Catch::Contains("cam0/data.csv:3") && Catch::Contains(bad.filename().string()) &&
                                          Catch::Contains("cannot decode"));
  REQUIRE(stream.next(&im));
  CHECK(im.index == 2);
  // Removed after opening: reported as not found, by the stream.
  fs::remove(ds.stereo_frames()[2].cam1.path);
  stream.seek(2);
  CHECK_THROWS_WITH(stream.next(&im), Catch::Contains("cam1/data.csv:4") && Catch::Contains("not found"));
  CHECK_FALSE(stream.next(&im));
  CHECK_THROWS_WITH(load_gray_image(root / "nope.png"), Catch::Contains("nope.png") && Catch::Contains("not found"));
}

TEST_CASE("The fast PNG decoder gives OpenCV's pixels, and refuses damaged files with the reason", "[frontend][io]") {
  // Real EuRoC frames (written by OpenCV with adaptive filters, level 9: every filter type occurs)
  // and the project's own encoder (Up filter, Huffman-only), against OpenCV's decoder as reference.
  const fs::path tmp = fs::path(SULVIO_TEST_TMP) / "png_decoder";
  fs::create_directories(tmp);
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(kMicro / "mav0" / "cam0" / "data")) files.push_back(e.path());
  GrayImage synthetic;
  synthetic.width = 97, synthetic.height = 61;
  for (int i = 0; i < synthetic.width * synthetic.height; ++i) synthetic.pixels.push_back(static_cast<std::uint8_t>((i * 37) ^ (i >> 3)));
  save_gray_png(tmp / "own.png", synthetic);
  files.push_back(tmp / "own.png");
  for (const fs::path& f : files) {
    CAPTURE(f.string());
    const GrayImage fast = load_gray_image(f);
    const cv::Mat ref = cv::imread(f.string(), cv::IMREAD_UNCHANGED);
    REQUIRE(fast.width == ref.cols);
    REQUIRE(fast.height == ref.rows);
    std::size_t differ = 0;
    for (int y = 0; y < ref.rows; ++y)
      for (int x = 0; x < ref.cols; ++x) differ += fast.at(x, y) != ref.at<std::uint8_t>(y, x);
    CHECK(differ == 0);
  }
  CHECK(load_gray_image(tmp / "own.png").pixels == synthetic.pixels);
  // Damage: a flipped bit in the image data (CRC), a truncated file.
  std::ifstream in(files.front(), std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::vector<char> flipped = bytes;
  flipped[flipped.size() / 2] ^= 0x10;
  std::ofstream(tmp / "flipped.png", std::ios::binary).write(flipped.data(), static_cast<std::streamsize>(flipped.size()));
  std::ofstream(tmp / "truncated.png", std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 3));
  for (const char* name : {"flipped.png", "truncated.png"}) {
    try {
      load_gray_image(tmp / name);
      FAIL("a damaged PNG was accepted: " << name);
    } catch (const IoError& e) {
      CHECK(e.file() == tmp / name);
      CHECK(std::string(e.what()).find("corrupt PNG") != std::string::npos);
    }
  }
}
