#include <algorithm>
#include <cmath>

#include "common/numeric.hpp"
#include "common/stereo_brightness.hpp"

using namespace sulvio;

TEST_CASE("Stereo brightness ratio: the fitted slopes are those of a known tilt, saturated patches left out", "[tools]") {
  // cam0: a smooth pattern; cam1: the same scene 12 px to the left (a disparity), times
  // exp(0.08 u - 0.03 v), u and v the cam0 position's offset from the centre over the width.
  const int w = 752, h = 480;
  GrayImage im0, im1;
  im0.width = im1.width = w, im0.height = im1.height = h;
  im0.pixels.resize(static_cast<std::size_t>(w * h)), im1.pixels.resize(static_cast<std::size_t>(w * h));
  auto scene = [](double x, double y) { return 120.0 + 50.0 * std::sin(0.05 * x) * std::cos(0.07 * y); };
  const double bx = 0.08, by = -0.03, disparity = 12.0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = static_cast<std::size_t>(y * w + x);
      im0.pixels[i] = static_cast<std::uint8_t>(std::lround(scene(x, y)));
      const double x0 = x + disparity;  // cam1's pixel x sees what cam0 sees at x + disparity
      const double u = (x0 - 0.5 * w) / w, v = (y - 0.5 * h) / w;
      im1.pixels[i] = static_cast<std::uint8_t>(std::lround(std::min(255.0, scene(x0, y) * std::exp(bx * u + by * v))));
    }
  // A saturated blob in cam0: its matches must be left out, or they bias the fit.
  for (int y = 40; y < 120; ++y)
    for (int x = 600; x < 700; ++x) im0.pixels[static_cast<std::size_t>(y * w + x)] = 255;
  tools::StereoBrightnessRatio r;
  double sx = 0.0, sy = 0.0;
  r.add(im0, im1, Vec2(100, 100), Vec2(88, 100));
  CHECK_FALSE(r.fit(&sx, &sy));  // too few matches
  std::size_t offered = 1;
  for (int y = 20; y < h - 20; y += 16)
    for (int x = 30; x < w - 40; x += 16, ++offered) r.add(im0, im1, Vec2(x, y), Vec2(x - disparity, y));
  r.add(im0, im1, Vec2(2, 100), Vec2(-10, 100));  // outside the images: left out
  REQUIRE(r.fit(&sx, &sy));
  INFO("slopes " << sx << ", " << sy << " from " << r.count << " of " << offered << " matches");
  CHECK(r.count < offered - 20);  // the blob's (and the one off the image) are not counted
  CHECK(sx == Approx(bx).margin(0.002));
  CHECK(sy == Approx(by).margin(0.002));
}
