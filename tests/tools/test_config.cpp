// The estimator config: every key read and written, unknown keys and bad values refused with the
// file, line and key, and the bundled data/config/euroc.yaml equal to the defaults.
#include <catch2/catch.hpp>

#include "sulvio/config.hpp"
#include "sulvio/core/io_error.hpp"

using namespace sulvio;
using namespace sulvio::tools;

TEST_CASE("Config: the defaults round-trip through YAML, and overrides land in their field", "[tools][config]") {
  const estimator::EstimatorOptions d;
  const std::string yaml = config_to_yaml(d);
  CHECK(config_to_yaml(parse_config(yaml, "defaults.yaml")) == yaml);
  const auto o = parse_config(
      "mapping:\n  window_keyframes: 7\n  huber_px: 2.5\nfrontend:\n  equalization: clahe\n  ransac: 5pt\n"
      "learner:\n  name: uniform\n  options:\n    sigma_px: 0.4\ndeterministic: true\n",
      "c.yaml");
  CHECK(o.mapping.window_keyframes == 7);
  CHECK(o.mapping.huber_px == 2.5);
  CHECK(o.frontend.equalization == FrontendOptions::Equalization::kClahe);
  CHECK(o.frontend.ransac == RansacModel::kEssential5pt);
  CHECK(o.learner.options.at("sigma_px") == "0.4");
  CHECK(o.deterministic);
  CHECK(o.keyframe.max_interval_s == d.keyframe.max_interval_s);  // untouched keys keep the default
  // The written config says what was in effect, the learner's defaults included.
  const std::map<std::string, std::string> eff = {{"sigma_px", "0.4"}};
  CHECK(config_to_yaml(o, &eff).find("    sigma_px: 0.4\n") != std::string::npos);
}

TEST_CASE("Config: unknown keys and bad values are refused with the file, line and key", "[tools][config]") {
  CHECK_THROWS_WITH(parse_config("mapping:\n  window_keyframe: 7\n", "a.yaml"), Catch::Contains("a.yaml:2") && Catch::Contains("unknown key 'mapping.window_keyframe'"));
  CHECK_THROWS_WITH(parse_config("mappin:\n  window_keyframes: 7\n", "a.yaml"), Catch::Contains("a.yaml:1") && Catch::Contains("unknown section 'mappin'"));
  CHECK_THROWS_WITH(parse_config("tracking:\n  huber_px: soft\n", "a.yaml"), Catch::Contains("a.yaml:2") && Catch::Contains("'tracking.huber_px' must be a number"));
  CHECK_THROWS_WITH(parse_config("mapping:\n  window_keyframes: 2.5\n", "a.yaml"), Catch::Contains("must be an integer"));
  CHECK_THROWS_WITH(parse_config("frontend:\n  ransac: 7pt\n", "a.yaml"), Catch::Contains("'frontend.ransac' must be one of auto, 2pt, 5pt, none"));
  CHECK_THROWS_WITH(parse_config("mapping:\n  window_keyframes: 1\n", "a.yaml"), Catch::Contains("mapping.window_keyframes must be >= 2"));
  CHECK_THROWS_WITH(parse_config("keyframe:\n  still_parallax_px: 12.0\n", "a.yaml"), Catch::Contains("keyframe.still_parallax_px < keyframe.min_parallax_px"));
  CHECK_THROWS_WITH(parse_config("keyframe:\n  still_max_interval_s: 0.2\n", "a.yaml"), Catch::Contains("keyframe.max_interval_s <= keyframe.still_max_interval_s <= 15.0 s"));
  CHECK_THROWS_WITH(parse_config("keyframe:\n  still_max_interval_s: 20\n", "a.yaml"), Catch::Contains("half of the IMU the estimator keeps"));
  CHECK_THROWS_WITH(parse_config("imu: 3\n", "a.yaml"), Catch::Contains("'imu' is a section"));
  CHECK_THROWS_WITH(parse_config("mapping: [1, 2\n", "a.yaml"), Catch::Contains("not valid YAML"));
  CHECK_THROWS_AS(load_config("/nonexistent/config.yaml"), IoError);
}

TEST_CASE("Config: data/config/euroc.yaml holds every key at its default", "[tools][config]") {
  const auto o = load_config(std::string(SULVIO_DATA_DIR) + "/config/euroc.yaml");
  estimator::EstimatorOptions d;
  d.learner.options = {{"sigma_px", "1.0"}};  // the file states the uniform learner's default
  CHECK(config_to_yaml(o) == config_to_yaml(d));
}
