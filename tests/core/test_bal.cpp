// BAL reader: the bundled subset problem, and truncated or malformed files named by line.
#include <filesystem>
#include <fstream>

#include "common/numeric.hpp"
#include "sulvio/core/bal.hpp"
#include "sulvio/core/io_error.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {
fs::path write(const std::string& name, const std::string& text) {
  fs::create_directories(SULVIO_TEST_TMP);
  const fs::path p = fs::path(SULVIO_TEST_TMP) / name;
  std::ofstream(p) << text;
  return p;
}
// 2 cameras, 1 point, 2 observations.
std::string tiny_header_and_obs() { return "2 1 2\n0 0 -1.5e+01 2.0\n1 0 3.0 4.0\n"; }
std::string params(int n) {
  std::string s;
  for (int i = 0; i < n; ++i) s += std::to_string(0.5 * i) + "\n";
  return s;
}
}  // namespace

TEST_CASE("BAL reader reads the bundled Ladybug subset", "[core][bal]") {
  const BalProblem p = read_bal(fs::path(SULVIO_DATA_DIR) / "bal" / "bal-ladybug-problem-49-7776-pre-shrink-1800.txt");
  CHECK(p.num_cameras == 49);
  CHECK(p.num_points == 1800);
  CHECK(p.observations.size() == 10863);
  CHECK(p.cameras.size() == 49 * 9);
  CHECK(p.points.size() == 1800 * 3);
}

TEST_CASE("BAL reader parses a tiny file exactly", "[core][bal]") {
  const BalProblem p = read_bal(write("tiny.bal", tiny_header_and_obs() + params(18) + params(3)));
  REQUIRE(p.observations.size() == 2);
  CHECK(p.observations[0].uv == Eigen::Vector2d(-15.0, 2.0));
  CHECK(p.observations[1].camera == 1);
  CHECK(p.cameras[17] == 8.5);
  CHECK(p.points[2] == 1.0);
}

TEST_CASE("BAL reader names the line of a truncated or malformed file", "[core][bal]") {
  CHECK_THROWS_WITH(read_bal(write("trunc.bal", tiny_header_and_obs() + params(10))),
                    Catch::Contains("trunc.bal:13") && Catch::Contains("unexpected end of file") && Catch::Contains("camera parameter 10 of 18"));
  CHECK_THROWS_WITH(read_bal(write("trunc_obs.bal", "2 1 3\n0 0 1 2\n")), Catch::Contains("trunc_obs.bal:2") && Catch::Contains("observation"));
  CHECK_THROWS_WITH(read_bal(write("bad_num.bal", "2 1 2\n0 0 1.5x 2\n")), Catch::Contains("bad_num.bal:2") && Catch::Contains("malformed x"));
  CHECK_THROWS_WITH(read_bal(write("bad_idx.bal", "2 1 2\n0 0 1 2\n5 0 1 2\n")), Catch::Contains("bad_idx.bal:3") && Catch::Contains("camera index 5"));
  CHECK_THROWS_WITH(read_bal(write("nan.bal", tiny_header_and_obs() + params(4) + "nan\n" + params(16))), Catch::Contains("nan.bal:8"));
  CHECK_THROWS_WITH(read_bal(write("header.bal", "2 -1 2\n")), Catch::Contains("header.bal:1") && Catch::Contains("implausible header"));
  CHECK_THROWS_WITH(read_bal(write("extra.bal", tiny_header_and_obs() + params(21) + "7\n")), Catch::Contains("extra.bal:25") && Catch::Contains("trailing"));
  CHECK_THROWS_WITH(read_bal(write("fields.bal", "2 1 2\n0 0 1 2 3\n")), Catch::Contains("fields.bal:2") && Catch::Contains("more than 4"));
}
