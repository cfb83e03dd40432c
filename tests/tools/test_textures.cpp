// Textures and rendered images carry what a feature tracker feeds on: mip levels are averages,
// sampling wraps, texture kinds differ in corner strength, the plain surfaces' grain is isotropic,
// rendered frames have corners at every pyramid level, and the renderer integrates the pixel's area
// at edges and along oblique footprints (both against a finer sensor's brute-force mean).
#include <algorithm>
#include <cmath>
#include <tuple>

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

/// Eigenvalues of the structure tensor (central differences, summed) over a (2r+1)^2 window at (x, y).
void structure(const Image& im, int x, int y, int r, double* lmin, double* lmax) {
  std::tie(*lmin, *lmax) = test::structure_eigenvalues([&](int u, int v) { return im.at(u, v); }, x - r, x + r, y - r, y + r, false);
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

TEST_CASE("Textures: the plain surfaces' grain is isotropic, as the real room's weak surfaces are", "[tools][sim]") {
  // Median lmin/lmax of the structure tensor over 7 x 7 windows, at the mip level where the grain's
  // finer cells (8 texels) are 2 texels across, as a plain surface a few metres away is imaged.
  // Real V1_01: windows with lmin 2-5 DN^2/px^2 have a median lmax/lmin of 2.4 (lmin/lmax 0.42); the
  // grain stretched 8:1 that it replaces had 10-12 in the rendered frames.
  auto median_ratio = [](sim::TextureKind k) {
    const int n = 256;
    const std::vector<float> v = sim::generate_texture(k, n, 11);
    Image im = half(half(Image{n, n, std::vector<double>(v.begin(), v.end())}));
    std::vector<double> ratios;
    for (int y = 4; y < im.h - 4; y += 3)
      for (int x = 4; x < im.w - 4; x += 3) {
        double lmin = 0, lmax = 0;
        structure(im, x, y, 3, &lmin, &lmax);
        if (lmax > 1e-9) ratios.push_back(lmin / lmax);
      }
    std::sort(ratios.begin(), ratios.end());
    return ratios[ratios.size() / 2];
  };
  const double grain = median_ratio(sim::TextureKind::kGrain), stripes = median_ratio(sim::TextureKind::kStripes);
  INFO("median lmin/lmax at mip level 2: grain " << grain << ", stripes " << stripes);
  CHECK(grain > 0.25);
  CHECK(stripes < 0.1);
}

namespace {

/// A room with a box 1.6-2.1 m in front of a camera at the origin looking along +x (world z up).
sim::SceneDescription box_room(double contrast_scale) {
  sim::SceneDescription d;
  d.seed = 7;
  d.room = {Vec3(-4.0, -4.0, -0.3), Vec3(6.0, 4.0, 3.0)};
  d.boxes = {{Vec3(1.6, -0.35, -0.3), Vec3(2.1, 0.25, 0.4), 0.2}, {Vec3(3.0, 0.5, -0.3), Vec3(3.3, 0.9, 1.2), 0.5}};
  d.contrast_scale = contrast_scale;
  d.texture_size = 256;
  return d;
}

SE3 looking_along_x(double pitch_down_rad) {
  Mat3 R;
  R << 0, 0, 1, -1, 0, 0, 0, -1, 0;  // camera x: world -y, y: world -z, z (optical axis): world x
  const Mat3 pitch = Eigen::AngleAxisd(pitch_down_rad, Vec3::UnitY()).toRotationMatrix();
  return SE3(SO3::from_matrix(pitch * R), Vec3::Zero());
}

/// Sharp radiance and ranges of `scene` at T_w_c through a w x h pinhole camera of focal f, its
/// principal point at the image centre.
void render_view(const sim::Scene& scene, const SE3& T_w_c, int w, int h, double f, const sim::PhotometricOptions& o, std::vector<float>* rad,
                 std::vector<float>* range) {
  static const sim::TextureBank bank(3, 256);
  const PinholeCamera cam(w, h, Vec4(f, f, 0.5 * (w - 1), 0.5 * (h - 1)), DistortionModel::kNone, Vec4::Zero());
  sim::CameraRenderer(cam, o).render_sharp(scene, bank, T_w_c, rad, range);
}

/// The reference for the pixel's area: the same view through a sensor `s` times finer, one ray per fine
/// pixel, averaged over each s x s block: fine pixel X sees coarse coordinate (X + 0.5) / s - 0.5 (both
/// principal points at their image's centre: s (w - 1) / 2 + (s - 1) / 2 = (s w - 1) / 2).
std::vector<float> fine_reference(const sim::Scene& scene, const SE3& T_w_c, int w, int h, double f, int s) {
  std::vector<float> rad, range;
  render_view(scene, T_w_c, w * s, h * s, f * s, sim::PhotometricOptions{}, &rad, &range);
  std::vector<float> out(static_cast<std::size_t>(w * h), 0.0f);
  for (int Y = 0; Y < h * s; ++Y)
    for (int X = 0; X < w * s; ++X) out[static_cast<std::size_t>((Y / s) * w + X / s)] += rad[static_cast<std::size_t>(Y * w * s + X)] / (s * s);
  return out;
}

}  // namespace

TEST_CASE("Renderer: edge pixels integrate the pixel's area, as a 6x finer sensor does", "[tools][sim]") {
  // Untextured surfaces: the only structure is the box's silhouette and the patches' borders.
  const sim::Scene scene(box_room(0.0));
  const int w = 320, h = 240;
  const double f = 400.0;
  const SE3 T_w_c = looking_along_x(0.05);
  sim::PhotometricOptions one, area;
  area.edge_samples = 3;
  std::vector<float> r1, ra, range1, rangea;
  render_view(scene, T_w_c, w, h, f, one, &r1, &range1);
  render_view(scene, T_w_c, w, h, f, area, &ra, &rangea);
  const std::vector<float> ref = fine_reference(scene, T_w_c, w, h, f, 6);
  double err1 = 0.0, erra = 0.0;
  int edges = 0, same = 0;
  for (std::size_t i = 0; i < ref.size(); ++i) {
    same += ra[i] == r1[i];
    // Where one ray is off by more than half the step that marks an edge (0.15): the pixel straddles
    // an edge at least that strong, which the renderer must integrate.
    if (std::abs(r1[i] - ref[i]) < 0.075f) continue;
    err1 += std::abs(r1[i] - ref[i]);
    erra += std::abs(ra[i] - ref[i]);
    ++edges;
  }
  CHECK(rangea == range1);  // the truth keeps the centre ray
  INFO(edges << " pixels where one ray misses the area's mean: mean error " << err1 / edges << " with one ray, " << erra / edges << " with 3 x 3");
  REQUIRE(edges > 200);
  CHECK(erra < 0.45 * err1);  // 3 x 3 rays on straight edges: about a third of one ray's error
  CHECK(same > static_cast<int>(ref.size()) * 8 / 10);  // away from edges nothing changes
}

TEST_CASE("Renderer: oblique textures are filtered along the slope, closer to the pixel's area than one isotropic sample", "[tools][sim]") {
  const sim::Scene scene(box_room(1.0));
  const int w = 160, h = 120;
  const double f = 200.0;
  const PinholeCamera cam(w, h, Vec4(f, f, 0.5 * (w - 1), 0.5 * (h - 1)), DistortionModel::kNone, Vec4::Zero());
  const SE3 T_w_c = looking_along_x(0.0);  // the floor 0.3 m below: seen at 5-15 degrees from 1.2 m on
  sim::PhotometricOptions iso, aniso;
  aniso.anisotropic_samples = 4;
  std::vector<float> ri, ra, range;
  render_view(scene, T_w_c, w, h, f, iso, &ri, &range);
  render_view(scene, T_w_c, w, h, f, aniso, &ra, &range);
  const std::vector<float> ref = fine_reference(scene, T_w_c, w, h, f, 8);
  double erri = 0.0, erra = 0.0;
  int floor = 0;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = static_cast<std::size_t>(y * w + x);
      Vec3 b;
      if (range[i] <= 0.0f || !cam.unproject(Vec2(x, y), &b)) continue;
      const Vec3 d = T_w_c.so3() * b;
      const Vec3 p = T_w_c.translation() + static_cast<double>(range[i]) * d;
      if (std::abs(p.z() + 0.3) > 1e-6 || std::abs(d.z()) > 0.25 || p.x() > 1.5) continue;  // the floor, seen obliquely, before the box
      erri += std::abs(ri[i] - ref[i]);
      erra += std::abs(ra[i] - ref[i]);
      ++floor;
    }
  INFO(floor << " oblique floor pixels: mean error against the 8x finer sensor " << erri / floor << " isotropic, " << erra / floor << " anisotropic");
  REQUIRE(floor > 500);
  CHECK(erra < 0.8 * erri);
}

TEST_CASE("Scene: markings sit inside their patch, on the plain material they leave unchanged", "[tools][sim]") {
  // A room with every region plain (no lights) and a marking on every patch, against the same room
  // without markings: outside its rectangle a patch is exactly the plain material, inside it is the
  // marking, and the radiance follows.
  sim::SceneDescription d;
  d.room.lo = Vec3(-6, -6, -1.5);
  d.room.hi = Vec3(6, 6, 2.5);
  d.contrast_scale = 1.3;
  d.materials.region_m = 3.0;
  d.materials.plain_share = 1.0;
  d.materials.marking_share = 1.0;
  d.materials.marking_min_m = 0.05;
  d.materials.marking_max_m = 0.6;
  d.materials.marking_contrast_min = 1.2;
  d.materials.marking_contrast_max = 2.5;
  const sim::Scene marked(d);
  d.materials.marking_share = 0.0;
  const sim::Scene plain(d);
  const sim::TextureBank bank(3, 256);
  int inside = 0, outside = 0, differ = 0;
  for (int face = 0; face < 6; ++face)
    for (std::int64_t i = -3; i < 3; ++i)
      for (std::int64_t j = -2; j < 2; ++j) {
        const sim::Patch p = marked.patch_cell(face, i, j), q = plain.patch_cell(face, i, j);
        REQUIRE(p.marked);
        REQUIRE_FALSE(q.marked);
        CHECK(p.kind == q.kind);
        CHECK(p.texel_m == q.texel_m);
        CHECK(p.contrast == q.contrast);
        CHECK(p.mean == q.mean);
        // Inside the cell, sides within the range.
        CHECK(p.mark_u0 >= static_cast<double>(i) * d.patch_m);
        CHECK(p.mark_u1 <= static_cast<double>(i + 1) * d.patch_m + 1e-12);
        CHECK(p.mark_v0 >= static_cast<double>(j) * d.patch_m);
        CHECK(p.mark_v1 <= static_cast<double>(j + 1) * d.patch_m + 1e-12);
        for (const double side : {p.mark_u1 - p.mark_u0, p.mark_v1 - p.mark_v0}) {
          CHECK(side >= 0.05 - 1e-12);
          CHECK(side <= 0.6 + 1e-12);
        }
        CHECK(p.mark.contrast >= 1.3 * 1.2 - 1e-12);
        CHECK(p.mark.contrast <= 1.3 * 2.5 + 1e-12);
        CHECK((p.mark.kind == sim::TextureKind::kMondrian || p.mark.kind == sim::TextureKind::kDots || p.mark.kind == sim::TextureKind::kChecker));
        // The radiance on the floor (face 5, seen from above) inside and outside the marking.
        if (face != 5) continue;
        const double uc = 0.5 * (p.mark_u0 + p.mark_u1), vc = 0.5 * (p.mark_v0 + p.mark_v1);
        const Vec3 down(0, 0, -1);
        const double z = d.room.lo.z();
        CHECK(&p.at(uc, vc) == static_cast<const sim::Surface*>(&p.mark));
        const double r_in = marked.radiance(bank, 5, Vec3(uc, vc, z), down, 0.003), r_plain = plain.radiance(bank, 5, Vec3(uc, vc, z), down, 0.003);
        ++inside;
        if (std::abs(r_in - r_plain) > 1e-3) ++differ;
        // Points of the cell outside the rectangle, beside it in u and in v.
        const double u_lo = static_cast<double>(i) * d.patch_m, v_lo = static_cast<double>(j) * d.patch_m;
        const double uo = p.mark_u0 - u_lo > 0.02 ? u_lo + 0.01 : p.mark_u1 + 0.01;
        const double vo = p.mark_v0 - v_lo > 0.02 ? v_lo + 0.01 : p.mark_v1 + 0.01;
        for (const auto& [pu, pv] : {std::pair{uo, vc}, std::pair{uc, vo}}) {
          if (pu >= u_lo + d.patch_m || pv >= v_lo + d.patch_m) continue;
          ++outside;
          CHECK(&p.at(pu, pv) == static_cast<const sim::Surface*>(&p));
          CHECK(marked.radiance(bank, 5, Vec3(pu, pv, z), down, 0.003) == plain.radiance(bank, 5, Vec3(pu, pv, z), down, 0.003));
        }
      }
  INFO(inside << " markings probed, " << differ << " differ from the plain material at their centre; " << outside << " points outside");
  CHECK(inside == 24);
  CHECK(outside >= 24);
  CHECK(differ >= 18);
  // Each patch draws its own rectangle (the patches of one 3 m region share the material, not the marking).
  std::vector<double> offsets;
  for (std::int64_t i = 0; i < 3; ++i)
    for (std::int64_t j = 0; j < 3; ++j) {
      const sim::Patch p = marked.patch_cell(5, i, j);
      offsets.push_back(p.mark_u0 - static_cast<double>(i) * d.patch_m);
    }
  std::sort(offsets.begin(), offsets.end());
  CHECK(std::adjacent_find(offsets.begin(), offsets.end()) == offsets.end());
  // The share is the probability of a marking; a side never exceeds the patch.
  d.materials.marking_share = 0.5;
  d.patch_m = 0.4;  // below marking_max_m
  const sim::Scene half(d);
  int cells = 0, with = 0;
  for (int face = 0; face < 6; ++face)
    for (std::int64_t i = -10; i < 10; ++i)
      for (std::int64_t j = -5; j < 5; ++j) {
        const sim::Patch p = half.patch_cell(face, i, j);
        ++cells;
        if (!p.marked) continue;
        ++with;
        CHECK(p.mark_u1 - p.mark_u0 <= 0.4 + 1e-12);
        CHECK(p.mark_v1 - p.mark_v0 <= 0.4 + 1e-12);
        CHECK(p.mark_u0 >= static_cast<double>(i) * 0.4 - 1e-12);
        CHECK(p.mark_u1 <= static_cast<double>(i + 1) * 0.4 + 1e-12);
      }
  INFO(with << " of " << cells << " patches marked at a share of 0.5");
  CHECK(std::abs(static_cast<double>(with) / cells - 0.5) < 0.06);  // 1200 draws: 4 sigma is 0.058
}

TEST_CASE("Renderer: a displaced vignetting centre moves the brightest point of a uniform wall there", "[tools][sim]") {
  // One untextured patch over the whole far wall (patch_m 100 m, the wall's face coordinates all
  // positive): uniform radiance, so the image is the vignette times a constant.
  sim::SceneDescription d;
  d.seed = 3;
  d.room = {Vec3(-4.0, 0.5, 0.5), Vec3(6.0, 8.0, 4.0)};
  d.patch_m = 100.0;
  d.contrast_scale = 0.0;
  d.texture_size = 64;
  const sim::Scene scene(d);
  static const sim::TextureBank bank(3, 64);
  const int w = 640, h = 480;
  const PinholeCamera cam(w, h, Vec4(600.0, 600.0, 0.5 * (w - 1), 0.5 * (h - 1)), DistortionModel::kNone, Vec4::Zero());
  SE3 T_w_c = looking_along_x(0.0);
  T_w_c = SE3(T_w_c.so3(), Vec3(0.0, 4.25, 2.25));
  // The brightest point: the centre of a quadratic fitted to log DN over a window around where it is
  // expected (the cos^4 law is nearly symmetric about its centre, so a symmetric window hardly
  // biases it).
  const int kHalf = 60;  // px; over +-120 the off-axis asymmetry of the law moves the fitted centre by 1 px, within +-40 the 8-bit steps do
  auto centre_of = [&](double dx, double dy) {
    sim::PhotometricOptions o;
    o.vignetting = 0.28;
    GrayImage im;
    sim::CameraRenderer(cam, o, {}, SE3(), Vec2(dx, dy)).render(scene, bank, {T_w_c, T_w_c, T_w_c}, 1.0, 1, &im);
    const double cx = 0.5 * (w - 1) + dx, cy = 0.5 * (h - 1) + dy;
    Eigen::Matrix<double, 5, 5> A = Eigen::Matrix<double, 5, 5>::Zero();
    Eigen::Matrix<double, 5, 1> b = Eigen::Matrix<double, 5, 1>::Zero();
    int used = 0;
    for (int y = static_cast<int>(cy) - kHalf; y <= static_cast<int>(cy) + kHalf; ++y)
      for (int x = static_cast<int>(cx) - kHalf; x <= static_cast<int>(cx) + kHalf; ++x) {
        const int p = im.pixels[static_cast<std::size_t>(y * w + x)];
        REQUIRE(p > 20);
        REQUIRE(p < 250);
        const double u = x - cx, v = y - cy;
        Eigen::Matrix<double, 5, 1> row;
        row << 1.0, u, v, u * u, v * v;
        A += row * row.transpose();
        b += row * std::log(static_cast<double>(p));
        ++used;
      }
    const Eigen::Matrix<double, 5, 1> c = A.ldlt().solve(b);
    REQUIRE(c(3) < 0.0);
    REQUIRE(c(4) < 0.0);
    return Vec2(cx - 0.5 * c(1) / c(3), cy - 0.5 * c(2) / c(4));
  };
  const Vec2 centred = centre_of(0.0, 0.0), displaced = centre_of(30.0, -7.0);
  INFO("brightest point centred " << centred.transpose() << ", displaced " << displaced.transpose() << ", principal point 319.5 239.5");
  CHECK((centred - Vec2(319.5, 239.5)).norm() < 0.3);  // 0.15 px (2026-12-24)
  CHECK((displaced - Vec2(349.5, 232.5)).norm() < 0.3);  // 0.19 px
}
