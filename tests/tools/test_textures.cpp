// Textures and rendered images carry what a feature tracker feeds on: mip levels are averages,
// sampling wraps, texture kinds differ in corner strength, and rendered frames have corners at
// every pyramid level.
#include <algorithm>
#include <cmath>

#include "common/numeric.hpp"
#include "sim/simulation.hpp"
#include "sim/texture.hpp"
#include "sulvio/core/trajectory_io.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {

struct Image {
  int w, h;
  std::vector<double> px;
  double at(int x, int y) const { return px[static_cast<std::size_t>(y * w + x)]; }
};

Image half(const Image& a) {
  Image b{a.w / 2, a.h / 2, {}};
  b.px.resize(static_cast<std::size_t>(b.w * b.h));
  for (int y = 0; y < b.h; ++y)
    for (int x = 0; x < b.w; ++x)
      b.px[static_cast<std::size_t>(y * b.w + x)] = 0.25 * (a.at(2 * x, 2 * y) + a.at(2 * x + 1, 2 * y) + a.at(2 * x, 2 * y + 1) + a.at(2 * x + 1, 2 * y + 1));
  return b;
}

/// Eigenvalues of the structure tensor (central differences) over a (2r+1)^2 window at (x, y).
void structure(const Image& im, int x, int y, int r, double* lmin, double* lmax) {
  double a = 0, b = 0, c = 0;
  for (int v = y - r; v <= y + r; ++v)
    for (int u = x - r; u <= x + r; ++u) {
      const double gx = 0.5 * (im.at(u + 1, v) - im.at(u - 1, v)), gy = 0.5 * (im.at(u, v + 1) - im.at(u, v - 1));
      a += gx * gx, b += gx * gy, c += gy * gy;
    }
  const double m = 0.5 * (a + c), d = std::sqrt(0.25 * (a - c) * (a - c) + b * b);
  *lmin = m - d;
  *lmax = m + d;
}

}  // namespace

TEST_CASE("Textures: mip levels average, sampling wraps", "[tools][sim]") {
  const sim::MipTexture t(64, sim::generate_texture(sim::TextureKind::kMondrian, 64, 3));
  CHECK(t.levels() == 7);
  for (int y = 0; y < 32; y += 5)
    for (int x = 0; x < 32; x += 3) {
      const double avg = 0.25 * (t.texel(0, 2 * x, 2 * y) + t.texel(0, 2 * x + 1, 2 * y) + t.texel(0, 2 * x, 2 * y + 1) + t.texel(0, 2 * x + 1, 2 * y + 1));
      CHECK(std::abs(t.texel(1, x, y) - avg) <= 1.0 / 255.0 + 1e-6);  // 8-bit storage
    }
  CHECK(t.sample(10.3, 20.7, 0.4) == Approx(t.sample(10.3 + 64, 20.7 - 128, 0.4)).margin(1e-5));
  CHECK(t.sample(10.5, 20.5, 0.0) == Approx(t.texel(0, 10, 20)).margin(1e-6));  // texel centres at +0.5
}

TEST_CASE("Textures: kinds differ in corner strength (feature quality varies)", "[tools][sim]") {
  auto median_corner = [](sim::TextureKind k, double* aperture) {
    const int n = 256;
    const std::vector<float> v = sim::generate_texture(k, n, 9);
    Image im{n, n, std::vector<double>(v.begin(), v.end())};
    std::vector<double> mins, ratios;
    for (int y = 8; y < n - 8; y += 8)
      for (int x = 8; x < n - 8; x += 8) {
        double lmin = 0, lmax = 0;
        structure(im, x, y, 3, &lmin, &lmax);
        mins.push_back(lmin);
        if (lmax > 1e-6) ratios.push_back(lmin / lmax);
      }
    std::sort(mins.begin(), mins.end());
    std::sort(ratios.begin(), ratios.end());
    *aperture = ratios.empty() ? 0.0 : ratios[ratios.size() / 2];
    return mins[mins.size() * 3 / 4];  // upper quartile: the trackable part
  };
  double ap_m = 0, ap_s = 0, ap_f = 0, ap_d = 0;
  const double mondrian = median_corner(sim::TextureKind::kMondrian, &ap_m);
  const double dots = median_corner(sim::TextureKind::kDots, &ap_d);
  const double flat = median_corner(sim::TextureKind::kFlat, &ap_f);
  median_corner(sim::TextureKind::kStripes, &ap_s);
  INFO("upper-quartile min eigenvalue: mondrian " << mondrian << ", dots " << dots << ", flat " << flat
                                                   << "; median lmin/lmax: mondrian " << ap_m << ", stripes " << ap_s);
  CHECK(mondrian > 100.0 * flat);
  CHECK(dots > 100.0 * flat);
  CHECK(ap_s < 0.2 * ap_m);  // stripes: edges without corners (aperture problem)
}

TEST_CASE("Rendered frames have corners at every pyramid level", "[tools][sim]") {
  std::vector<std::size_t> lines;
  const fs::path gt = fs::path(SULVIO_DATA_DIR) / "euroc" / "V1_01_easy" / "groundtruth_official.txt";
  sim::SimulationOptions o;
  o.start_s = 25.0;
  o.seconds = 1.1;
  const sim::Simulation s = sim::Simulation::create(read_trajectory(gt, &lines), gt, lines, fs::path(SULVIO_DATA_DIR) / "euroc" / "calibration", o);
  const GrayImage g = s.render(0, 10);
  Image level{g.width, g.height, std::vector<double>(g.pixels.begin(), g.pixels.end())};
  for (int l = 0; l < 4; ++l) {
    // Corners: windows whose smaller structure-tensor eigenvalue is strong (gradients in DN).
    int corners = 0, windows = 0;
    for (int y = 6; y < level.h - 6; y += 6)
      for (int x = 6; x < level.w - 6; x += 6, ++windows) {
        double lmin = 0, lmax = 0;
        structure(level, x, y, 2, &lmin, &lmax);
        if (lmin > 25.0 * 25.0) ++corners;  // about a 10 DN step across the window in both directions
      }
    INFO("pyramid level " << l << ": " << corners << " of " << windows << " windows are corners");
    CHECK(corners >= 20);
    CHECK(corners < windows * 3 / 4);  // and not everything: weak regions exist
    level = half(level);
  }
}
