// The simulator against independent computation: its noise-free IMU integrated from the initial
// state must reproduce the ground truth; markers found in rendered images must sit where the
// calibration projects them (both cameras, so T_BS too); the truth API must agree with itself and
// the renderer; the same seed must give the same bytes, and the folder must read back through the
// EuRoC reader and rebuild the same simulation; bad input must name the file and line.
#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "common/numeric.hpp"
#include "sim/simulation.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/factors/imu_preintegration.hpp"
#include "sulvio/frontend/image_stream.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {

const fs::path kData = SULVIO_DATA_DIR;
const fs::path kGt = kData / "euroc" / "V1_01_easy" / "groundtruth_official.txt";
const fs::path kCalib = kData / "euroc" / "calibration";
const fs::path kTmp = SULVIO_TEST_TMP;

struct Input {
  Trajectory traj;
  std::vector<std::size_t> lines;
};
const Input& input() {
  static const Input in = [] {
    Input i;
    i.traj = read_trajectory(kGt, &i.lines);
    return i;
  }();
  return in;
}

sim::Simulation make(double start_s, double seconds, std::uint64_t seed, sim::SimulationOptions o = {}) {
  o.start_s = start_s;
  o.seconds = seconds;
  o.seed = seed;
  return sim::Simulation::create(input().traj, kGt, input().lines, kCalib, o);
}

/// A fresh folder `dir` holding `seconds` of the given preset from start_s.
sim::Simulation written(const fs::path& dir, const std::string& preset, double start_s, double seconds, std::uint64_t seed) {
  fs::remove_all(dir);
  sim::SimulationOptions o;
  o.preset = sim::preset(preset);
  sim::Simulation s = make(start_s, seconds, seed, o);
  s.write(dir, false);
  return s;
}

std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

/// Every regular file under dir, relative path -> bytes.
std::map<std::string, std::string> tree(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = read_bytes(e.path());
  return out;
}

sim::Preset noise_free() {
  sim::Preset p = sim::preset("easy");
  p.exposure_s = 0.0;
  p.gain_amplitude = 0.0;
  p.photometric.vignetting = 0.0;
  p.photometric.read_noise_dn = 0.0;
  p.photometric.shot_noise_dn = 0.0;
  return p;
}

}  // namespace

TEST_CASE("Simulator: noise-free IMU reproduces the ground truth after 5 s", "[tools][sim]") {
  const sim::Simulation s = make(20.0, 5.2, 1);
  const sim::SynthesizedImu imu = s.imu(false);
  const GroundTruthState& a = imu.truth.front();
  // The ground truth's velocity is the derivative of its positions (central differences, 1 ms).
  for (std::size_t i = 0; i < imu.truth.size(); i += 97) {
    const int64_t t = imu.truth[i].t_ns, h = 1'000'000;
    const Vec3 v_num = (s.T_w_b(t + h).translation() - s.T_w_b(t - h).translation()) / 2e-3;
    CHECK((imu.truth[i].v_w - v_num).norm() < 1e-4);
  }
  const int64_t t1 = a.t_ns + 5'000'000'000LL;
  const auto pre = ImuPreintegration::integrate_window(imu.samples, a.t_ns, t1, a.b_g, a.b_a, s.imu_calibration().noise);
  const GroundTruthState& b = *std::find_if(imu.truth.begin(), imu.truth.end(), [&](const GroundTruthState& x) { return x.t_ns == t1; });
  const Vec3 g(0, 0, -9.81);
  const double T = pre.dt_s();
  const SO3 R = a.T_w_b.so3() * pre.delta_R();
  const Vec3 p = a.T_w_b.translation() + a.v_w * T + 0.5 * g * T * T + a.T_w_b.so3() * pre.delta_p();
  const double rot_err = (R.inverse() * b.T_w_b.so3()).log().norm(), pos_err = (p - b.T_w_b.translation()).norm();
  INFO("after 5 s: rotation " << rot_err << " rad, position " << pos_err << " m");
  CHECK(rot_err < 1e-4);
  CHECK(pos_err < 1e-3);
  // The noisy IMU differs from the ideal one by about the white-noise level.
  const sim::SynthesizedImu noisy = s.imu(true);
  double sq = 0.0;
  for (std::size_t k = 0; k < noisy.samples.size(); ++k)
    sq += (noisy.samples[k].gyro_rad_s - imu.samples[k].gyro_rad_s - (noisy.truth[k].b_g - imu.truth[k].b_g)).squaredNorm();
  const double measured = std::sqrt(sq / (3.0 * static_cast<double>(noisy.samples.size())));
  const double expected = s.imu_calibration().noise.gyro_noise_density * std::sqrt(s.imu_calibration().rate_hz);
  CHECK(measured == Approx(expected).epsilon(0.05));
}

struct MarkerResult {
  int measured = 0;
  double worst = 0.0;           ///< px, against the projection of the rig that renders
  std::vector<double> to_written;  ///< px, distance of each marker to the written calibration's projection
  double median_written() {
    std::sort(to_written.begin(), to_written.end());
    return to_written.empty() ? 0.0 : to_written[to_written.size() / 2];
  }
};

/// Markers placed on surfaces, found in rendered 8-bit images by their centroid, against the truth
/// API's projection (the rendering rig) and the written calibration's.
MarkerResult markers_against_projection(const sim::CalibrationErrorOptions& calibration_error) {
  // A first simulation gives the scene; markers go on surfaces that cam0 sees at chosen pixels.
  sim::SimulationOptions o;
  o.preset = noise_free();
  o.preset.calibration_error = calibration_error;
  const sim::Simulation base = make(30.0, 1.2, 7, o);
  sim::SceneDescription scene = base.scene().description();
  scene.contrast_scale = 0.0;  // flat faces: the marker is the only structure
  scene.patch_m = 1000.0;      // one patch (one brightness) per face
  struct Planned {
    std::size_t frame;
    Vec3 p_w;
    double sigma_m;
  };
  std::vector<Planned> planned;
  const double fx = 458.654;
  for (std::size_t frame : {std::size_t{2}, std::size_t{15}})
    for (const Vec2& uv : {Vec2(376, 240), Vec2(120, 90), Vec2(640, 400), Vec2(650, 80), Vec2(100, 390)}) {
      const auto sp = base.point_at(0, base.frame_times()[frame], uv);
      REQUIRE(sp);
      // 1 px standard deviation in the image: small, because on a tilted face perspective moves a
      // dot's centroid off its centre's projection by about sigma^2 tan(tilt) / f (0.03 px at 1.5 px).
      planned.push_back({frame, sp->p_w, 1.0 * sp->depth_m / fx});
      scene.markers.push_back({sp->p_w, 1.0 * sp->depth_m / fx, 0.4});
    }
  o.scene_override = scene;
  const sim::Simulation s = make(30.0, 1.2, 7, o);
  REQUIRE(s.frame_times() == base.frame_times());

  MarkerResult res;
  for (int cam = 0; cam < 2; ++cam)
    for (const Planned& m : planned) {
      const int64_t t = s.frame_times()[m.frame];
      const auto uv = s.project(cam, t, m.p_w);
      if (!uv) continue;
      // Where the written calibration (sensor.yaml) would put it.
      Vec2 uv_written;
      const SE3 T_w_c_written = s.T_w_b(t) * s.camera(cam).T_b_c;
      REQUIRE(s.camera(cam).model->project(T_w_c_written.inverse() * m.p_w, &uv_written));
      // The marker must be alone on one face within 5 sigma, and other markers far away.
      const auto centre_hit = s.point_at(cam, t, uv->array().round().matrix());
      REQUIRE(centre_hit);
      const double sigma_px = m.sigma_m * fx / centre_hit->depth_m;
      // 3.5 sigma: wider windows only add the quantization noise of background pixels far out.
      const int r = static_cast<int>(std::ceil(3.5 * sigma_px));
      const int cx = static_cast<int>(std::lround(uv->x())), cy = static_cast<int>(std::lround(uv->y()));
      if (cx - r < 0 || cy - r < 0 || cx + r >= 752 || cy + r >= 480) continue;
      bool clean = true;
      for (int y = cy - r; y <= cy + r && clean; ++y)
        for (int x = cx - r; x <= cx + r && clean; ++x) {
          const auto h = s.point_at(cam, t, Vec2(x, y));
          clean = h && h->face == centre_hit->face;
        }
      for (const Planned& other : planned)
        if (&other != &m && (other.p_w - m.p_w).norm() < 12.0 * m.sigma_m) clean = false;
      if (!clean) continue;
      const GrayImage img = s.render(cam, m.frame);
      // Background: the median of the window's border; centroid of the excess.
      std::vector<double> ring;
      for (int k = -r; k <= r; ++k) {
        ring.push_back(img.at(cx + k, cy - r));
        ring.push_back(img.at(cx + k, cy + r));
        ring.push_back(img.at(cx - r, cy + k));
        ring.push_back(img.at(cx + r, cy + k));
      }
      std::nth_element(ring.begin(), ring.begin() + static_cast<std::ptrdiff_t>(ring.size() / 2), ring.end());
      const double bg = ring[ring.size() / 2];
      double sw = 0.0, sx = 0.0, sy = 0.0;
      for (int y = cy - r; y <= cy + r; ++y)
        for (int x = cx - r; x <= cx + r; ++x) {
          const double w = img.at(x, y) - bg;
          sw += w, sx += w * x, sy += w * y;
        }
      // The dot is there (a tilted face shrinks it by the cosine of the tilt).
      REQUIRE(sw > 0.2 * 0.4 * 215.0 * 2.0 * M_PI * sigma_px * sigma_px);
      const Vec2 found(sx / sw, sy / sw);
      const double err = (found - *uv).norm();
      INFO("cam" << cam << " frame " << m.frame << ": projected " << uv->transpose() << ", found " << found.transpose());
      CHECK(err < 0.05);
      res.worst = std::max(res.worst, err);
      res.to_written.push_back((found - uv_written).norm());
      ++res.measured;
    }
  return res;
}

TEST_CASE("Simulator: markers in the images sit where the calibration projects them, in both cameras", "[tools][sim]") {
  MarkerResult r = markers_against_projection({});
  INFO("markers measured: " << r.measured << ", worst error " << r.worst << " px");
  CHECK(r.measured >= 10);  // both cameras contribute
  REQUIRE_FALSE(r.to_written.empty());
  CHECK(*std::max_element(r.to_written.begin(), r.to_written.end()) < 0.05);  // no calibration error: the written calibration is the rig
  WARN("marker centroid vs calibration projection: " << r.measured << " markers, worst " << r.worst << " px");
}

TEST_CASE("Simulator: with a calibration error the images follow the true rig, not the written sensor.yaml", "[tools][sim]") {
  // The euroc preset's error magnitudes (its IMU-camera part: Basalt's and the official EuRoC
  // calibration differ by about twice it), so that every marker is off the written calibration's
  // projection.
  sim::CalibrationErrorOptions e = sim::preset("euroc").calibration_error;
  MarkerResult r = markers_against_projection(e);
  const double median = r.median_written();
  INFO("markers measured: " << r.measured << ", worst error " << r.worst << " px, median distance to the written projection " << median << " px");
  CHECK(r.measured >= 10);
  CHECK(r.worst < 0.05);
  CHECK(median > 0.3);  // the errors add up to about 1 px; at some pixels they cancel
}

TEST_CASE("Simulator: the truth API agrees with itself and with the renderer's depths", "[tools][sim]") {
  const sim::Simulation s = make(40.0, 1.2, 11);
  const std::size_t frame = 5;
  const int64_t t = s.frame_times()[frame];
  std::vector<float> range;
  s.render(0, frame, &range);
  int checked = 0, hidden = 0, stereo = 0;
  double depth_min = 1e9, depth_max = 0.0;
  for (int y = 3; y < 480; y += 37)
    for (int x = 5; x < 752; x += 41) {
      const auto sp = s.point_at(0, t, Vec2(x, y));
      REQUIRE(sp);
      ++checked;
      // Back through the calibration to the same pixel, and the renderer's range is the truth's.
      const auto uv = s.project(0, t, sp->p_w);
      REQUIRE(uv);
      CHECK((*uv - Vec2(x, y)).norm() < 1e-6);
      CHECK(std::abs(range[static_cast<std::size_t>(y * 752 + x)] - sp->range_m) < 1e-5 * (1.0 + sp->range_m));
      CHECK(sp->depth_m > 0.3);
      depth_min = std::min(depth_min, sp->depth_m), depth_max = std::max(depth_max, sp->depth_m);
      // Seen from cam1 through T_BS, the same point is either visible where cam1's own ray meets it,
      // or hidden behind something nearer.
      if (const auto uv1 = s.project(1, t, sp->p_w, false)) {
        const auto sp1 = s.point_at(1, t, *uv1);
        REQUIRE(sp1);
        const double d1 = (sp->p_w - s.T_w_c(1, t).translation()).norm();
        if (s.project(1, t, sp->p_w)) {
          CHECK((sp1->p_w - sp->p_w).norm() < 1e-6);
          ++stereo;
        } else {
          CHECK(sp1->range_m < d1);
          ++hidden;
        }
      }
      // A point farther along the same ray is hidden behind the surface.
      const SE3 T = s.T_w_c(0, t);
      const Vec3 behind = T.translation() + (sp->p_w - T.translation()) * 1.2;
      CHECK_FALSE(s.project(0, t, behind));
      CHECK(s.project(0, t, behind, false));
    }
  INFO("checked " << checked << ", seen by cam1 " << stereo << ", hidden from cam1 " << hidden);
  CHECK(stereo > checked / 2);
  CHECK(depth_max > 3.0 * depth_min);
}

TEST_CASE("Simulator: the same seed gives the same bytes, and the folder reads back and rebuilds the simulation", "[tools][sim]") {
  const fs::path a = kTmp / "sim_a", b = kTmp / "sim_b", c = kTmp / "sim_c";
  for (const fs::path& p : {a, b, c}) fs::remove_all(p);
  sim::SimulationOptions hard;
  hard.preset = sim::preset("hard");  // IMU noise x2: the written sensor.yaml carries scaled densities
  const sim::Simulation s = make(12.0, 1.0, 5, hard);
  s.write(a, false);
  make(12.0, 1.0, 5, hard).write(b, false);
  const auto ta = tree(a / "mav0"), tb = tree(b / "mav0");
  REQUIRE(ta.size() == tb.size());
  CHECK(ta.size() == 2 * s.frame_times().size() + 11);  // images + 4 csv + 5 yaml + 2 sim files
  for (const auto& [name, bytes] : ta) {
    INFO(name);
    CHECK(tb.at(name) == bytes);
  }
  make(12.0, 1.0, 6, hard).write(c, false);
  const std::string first = std::to_string(s.frame_times()[0]) + ".png";
  CHECK(read_bytes(c / "mav0" / "cam0" / "data" / first) != ta.at("cam0/data/" + first));

  // The project's EuRoC reader takes it as a real sequence.
  const EurocDataset ds = EurocDataset::open(a, EurocOptions{.require_groundtruth = true});
  CHECK(ds.warnings().empty());
  REQUIRE(ds.stereo_frames().size() == s.frame_times().size());
  REQUIRE(ds.imu().size() == s.imu_times().size());
  CHECK(ds.imu_gap_count() == 0);
  const sim::SynthesizedImu imu = s.imu();
  for (std::size_t k = 0; k < imu.samples.size(); k += 37) {
    CHECK(ds.imu()[k].t_ns == imu.samples[k].t_ns);
    CHECK(ds.imu()[k].accel_m_s2 == imu.samples[k].accel_m_s2);  // %.17g: exact
    const GroundTruthState& g = ds.groundtruth()[k];
    CHECK((g.T_w_b.translation() - s.T_w_b(g.t_ns).translation()).norm() < 1e-8);
    CHECK((g.b_g - imu.truth[k].b_g).norm() < 1e-9);
  }
  CHECK(ds.cam1().T_b_c.translation().isApprox(s.camera(1).T_b_c.translation(), 1e-15));
  // Images decode to what the simulation renders, and the folder alone rebuilds the simulation.
  StereoImageStream stream(ds);
  StereoImages frame;
  REQUIRE(stream.next(&frame));
  const sim::Simulation again = sim::Simulation::load(a);
  CHECK(frame.cam0.pixels == again.render(0, 0).pixels);
  CHECK(frame.cam1.pixels == again.render(1, 0).pixels);
  CHECK(again.frame_times() == s.frame_times());
  StereoImages later;
  stream.seek(13);
  REQUIRE(stream.next(&later));
  CHECK(later.cam1.pixels == again.render(1, 13).pixels);
  // The IMU rebuilt from the folder is the written one (the yaml's scaled densities undone).
  CHECK(again.imu_calibration().noise.gyro_noise_density == Approx(s.imu_calibration().noise.gyro_noise_density).epsilon(1e-8));
  const sim::SynthesizedImu imu_again = again.imu();
  REQUIRE(imu_again.samples.size() == ds.imu().size());
  for (std::size_t k = 0; k < ds.imu().size(); k += 53) CHECK(imu_again.samples[k].gyro_rad_s == ds.imu()[k].gyro_rad_s);
  CHECK(ds.imu_calibration().noise.gyro_noise_density == Approx(2.0 * s.imu_calibration().noise.gyro_noise_density).epsilon(1e-8));
  const int64_t t = s.frame_times()[7];
  CHECK(again.T_w_c(1, t).translation() == s.T_w_c(1, t).translation());
  const auto p0 = s.point_at(0, t, Vec2(300, 200)), p1 = again.point_at(0, t, Vec2(300, 200));
  REQUIRE((p0 && p1));
  CHECK(p0->p_w == p1->p_w);

  // An existing folder is not overwritten unless asked.
  CHECK_THROWS_WITH(s.write(a, false), Catch::Contains("already exists"));
  CHECK(fs::exists(a / "mav0" / "cam0" / "data" / first));
  CHECK_NOTHROW(s.write(a, true));
  CHECK_FALSE(fs::exists(a / "mav0.partial"));
  // Never over an input: a loaded simulation written back onto its own folder is refused.
  CHECK_THROWS_WITH(again.write(a, true), Catch::Contains("would overwrite an input"));
  CHECK(fs::exists(a / "mav0" / "cam0" / "data" / first));
}

TEST_CASE("Simulator: bad input is an error naming the file and line", "[tools][sim]") {
  const Input& in = input();
  // A gap of 0.5 s inside the window.
  Trajectory gapped;
  std::vector<std::size_t> lines;
  const int64_t t0 = in.traj.front().t_ns;
  std::size_t after_gap = 0;
  for (std::size_t i = 0; i < in.traj.size(); ++i) {
    const double rel = 1e-9 * static_cast<double>(in.traj[i].t_ns - t0);
    if (rel > 3.0 && rel < 3.5) continue;
    if (rel >= 3.5 && after_gap == 0) after_gap = in.lines[i];
    gapped.push_back(in.traj[i]);
    lines.push_back(in.lines[i]);
  }
  sim::SimulationOptions o;
  o.seconds = 6.0;
  try {
    sim::Simulation::create(gapped, kGt, lines, kCalib, o);
    FAIL("a gap must be rejected");
  } catch (const IoError& e) {
    CHECK(e.file() == kGt);
    CHECK(e.line() == after_gap);
    CHECK_THAT(e.what(), Catch::Contains("gap of 0.5"));
  }
  // Unsorted rows and NaN: the trajectory reader names the line.
  fs::create_directories(kTmp);
  const fs::path bad = kTmp / "bad_gt.txt";
  {
    std::ofstream f(bad);
    f << "# t x y z qx qy qz qw\n1.0 0 0 0 0 0 0 1\n1.1 0 0 0 0 0 0 1\n1.05 0 0 0 0 0 0 1\n";
  }
  CHECK_THROWS_WITH(read_trajectory(bad), Catch::Contains("bad_gt.txt:4"));
  {
    std::ofstream f(bad);
    f << "1.0 0 0 0 0 0 0 1\n1.1 0 nan 0 0 0 0 1\n";
  }
  CHECK_THROWS_WITH(read_trajectory(bad), Catch::Contains("bad_gt.txt:2"));
  // A missing calibration names the file it looked for.
  try {
    sim::Simulation::create(in.traj, kGt, in.lines, kTmp / "no_such_calibration", o);
    FAIL("a missing calibration must be rejected");
  } catch (const IoError& e) {
    CHECK(e.file().filename() == "sensor.yaml");
    CHECK_THAT(e.what(), Catch::Contains("no_such_calibration"));
  }
  // A start past the end.
  o.start_s = 1e4;
  CHECK_THROWS_WITH(sim::Simulation::create(in.traj, kGt, in.lines, kCalib, o), Catch::Contains("past the end"));
  CHECK_THROWS_AS(sim::preset("extreme"), std::invalid_argument);
}

TEST_CASE("Simulator: sensor noise has the preset's variance, and blur follows the exposure", "[tools][sim]") {
  sim::SimulationOptions o;
  o.preset = sim::preset("medium");
  o.preset.exposure_s = 0.0;
  const sim::Simulation noisy = make(50.0, 1.2, 21, o);
  sim::SimulationOptions q = o;
  q.preset.photometric.read_noise_dn = 0.0;
  q.preset.photometric.shot_noise_dn = 0.0;
  q.scene_override = noisy.scene().description();
  const sim::Simulation clean = make(50.0, 1.2, 21, q);
  const GrayImage a = noisy.render(0, 4), b = clean.render(0, 4);
  // Normalized residuals; both images are quantized (variance 1/12 each).
  double sum = 0.0, sum2 = 0.0;
  std::size_t n = 0;
  const auto& ph = o.preset.photometric;
  for (std::size_t i = 0; i < a.pixels.size(); ++i) {
    const double dn = b.pixels[i];
    if (dn < 30 || dn > 220) continue;
    const double sigma2 = ph.read_noise_dn * ph.read_noise_dn + ph.shot_noise_dn * dn + 2.0 / 12.0;
    const double z = (a.pixels[i] - dn) / std::sqrt(sigma2);
    sum += z, sum2 += z * z, ++n;
  }
  REQUIRE(n > 100000);
  const double mean = sum / static_cast<double>(n), var = sum2 / static_cast<double>(n) - mean * mean;
  INFO("normalized noise: mean " << mean << ", variance " << var << " over " << n << " pixels");
  CHECK(std::abs(mean) < 0.02);
  CHECK(var == Approx(1.0).epsilon(0.06));

  // Motion blur against an independent reference: the average of sharp renderings at 24 instants
  // spread over the exposure (24) (away from depth edges, where the image-space blur ignores occlusion).
  sim::SimulationOptions blur = q;
  blur.preset.exposure_s = 0.08;  // V1_01 is slow: a long exposure makes the blur matter
  blur.preset.photometric.vignetting = 0.0;
  const sim::Simulation blurred = make(114.0, 1.2, 21, blur);
  double err_sum = 0.0, sharp_diff = 0.0;
  std::size_t used = 0;
  for (std::size_t f : {std::size_t{3}, std::size_t{9}, std::size_t{16}}) {
    const int64_t t = blurred.frame_times()[f];
    const GrayImage img = blurred.render(0, f);
    const double white = blur.preset.photometric.white_dn * blurred.gain(t);
    std::vector<double> ref(img.pixels.size(), 0.0);
    std::vector<float> rad, range, range_mid;
    for (int k = 0; k < 24; ++k) {
      const int64_t tk = t + static_cast<int64_t>(std::llround((-0.5 + (k + 0.5) / 24.0) * 0.08e9));
      blurred.render_sharp(0, tk, &rad, &range);
      for (std::size_t i = 0; i < ref.size(); ++i) ref[i] += white * rad[i] / 24.0;
    }
    blurred.render_sharp(0, t, &rad, &range_mid);
    for (int y = 20; y < img.height - 20; ++y)
      for (int x = 20; x < img.width - 20; ++x) {
        const std::size_t i = static_cast<std::size_t>(y * img.width + x);
        bool smooth = range_mid[i] > 0.0f;
        for (int d = -6; d <= 6 && smooth; d += 3)
          for (int e = -6; e <= 6 && smooth; e += 3)
            smooth = std::abs(range_mid[static_cast<std::size_t>((y + d) * img.width + x + e)] - range_mid[i]) < 0.02f * range_mid[i];
        if (!smooth) continue;
        err_sum += std::abs(img.pixels[i] - ref[i]);
        sharp_diff += std::abs(white * rad[i] - ref[i]);
        ++used;
      }
  }
  REQUIRE(used > 100000);
  INFO("80 ms exposure: mean |blurred - reference| " << err_sum / used << " DN; |sharp - reference| " << sharp_diff / used << " DN");
  CHECK(err_sum / used < 1.0);                 // quantization alone is 0.25
  CHECK(sharp_diff / used > 3.0 * err_sum / used);  // the motion is large enough to matter
}

TEST_CASE("Simulator: preset euroc's calibration and IMU errors are recorded and rebuilt exactly by load", "[tools][sim]") {
  const fs::path dir = kTmp / "sim_euroc";
  const sim::Simulation s = written(dir, "euroc", 12.0, 1.0, 5);
  const sim::Simulation again = sim::Simulation::load(dir);
  for (int c = 0; c < 2; ++c) {
    const auto& a = dynamic_cast<const PinholeCamera&>(*s.true_camera(c).model);
    const auto& b = dynamic_cast<const PinholeCamera&>(*again.true_camera(c).model);
    const auto& w = dynamic_cast<const PinholeCamera&>(*again.camera(c).model);
    CHECK(a.intrinsics() == b.intrinsics());
    CHECK(a.coefficients() == b.coefficients());
    CHECK(s.true_camera(c).T_b_c.translation() == again.true_camera(c).T_b_c.translation());
    CHECK(s.true_camera(c).T_b_c.so3().quaternion().coeffs() == again.true_camera(c).T_b_c.so3().quaternion().coeffs());
    // The written calibration is the input's, and the rig differs from it.
    CHECK(w.intrinsics() == dynamic_cast<const PinholeCamera&>(*s.camera(c).model).intrinsics());
    CHECK((a.intrinsics() - w.intrinsics()).norm() > 1e-3);
    CHECK((s.true_camera(c).T_b_c.inverse() * s.camera(c).T_b_c).log().norm() > 1e-5);
  }
  // The EuRoC reader sees the written calibration.
  const EurocDataset ds = EurocDataset::open(dir, EurocOptions{.require_groundtruth = true});
  CHECK(ds.cam1().T_b_c.translation() == s.camera(1).T_b_c.translation());
  CHECK(s.gyro_matrix() == again.gyro_matrix());
  CHECK(s.accel_matrix() == again.accel_matrix());
  CHECK_FALSE(s.gyro_matrix().isIdentity(1e-6));
  CHECK(again.imu_time_offset_ns() == 1'000'000);
  const sim::VehicleBody &vb = s.preset().vehicle_body, &vb_again = again.preset().vehicle_body;
  CHECK(vb.enabled());
  CHECK(vb_again.center_b == vb.center_b);
  CHECK(vb_again.semi_u_b == vb.semi_u_b);
  CHECK(vb_again.semi_v_b == vb.semi_v_b);
  CHECK(vb_again.radiance == vb.radiance);
  CHECK(vb_again.rim_radiance == vb.rim_radiance);
  CHECK(vb_again.rim_from == vb.rim_from);
  const sim::PhotometricOptions &ph = s.preset().photometric, &ph_again = again.preset().photometric;
  CHECK(ph.edge_samples == 3);
  CHECK(ph.edge_radiance_step == 0.05);  // preset euroc: the grain's edges integrate the pixel's area too
  CHECK(ph_again.edge_samples == ph.edge_samples);
  CHECK(ph_again.edge_radiance_step == ph.edge_radiance_step);
  CHECK(ph_again.edge_depth_step == ph.edge_depth_step);
  CHECK(ph_again.anisotropic_samples == ph.anisotropic_samples);
  // The markings and the layout (the boxes it placed are in the record too).
  const sim::SceneMaterials &mt = s.scene().description().materials, &mt_again = again.scene().description().materials;
  CHECK(mt.markings());
  CHECK(mt_again.marking_share == mt.marking_share);
  CHECK(mt_again.marking_min_m == mt.marking_min_m);
  CHECK(mt_again.marking_max_m == mt.marking_max_m);
  CHECK(mt_again.marking_contrast_min == mt.marking_contrast_min);
  CHECK(mt_again.marking_contrast_max == mt.marking_contrast_max);
  CHECK(s.preset().layout.floor_m2_per_box == 12.0);
  CHECK(again.preset().layout.floor_m2_per_box == s.preset().layout.floor_m2_per_box);
  CHECK(again.preset().layout.wall_m_per_box == s.preset().layout.wall_m_per_box);
  CHECK(again.preset().layout.floor_m2_per_pillar == s.preset().layout.floor_m2_per_pillar);
  CHECK(again.scene().description().boxes.size() == s.scene().description().boxes.size());
  CHECK(mt.marking_tape_share == 1.0);
  CHECK(mt_again.marking_tape_share == mt.marking_tape_share);
  CHECK(s.preset().room_encloses_trajectory);
  CHECK(again.preset().room_encloses_trajectory);
  // The cameras' vignetting centres (cam1's displaced in preset euroc).
  CHECK(s.preset().vignetting_displaced());
  for (int c = 0; c < 2; ++c)
    for (int k = 0; k < 2; ++k) CHECK(again.preset().vignetting_centre_px[c][k] == s.preset().vignetting_centre_px[c][k]);
  // Same IMU, same images (the auto-exposure's gains are recomputed from the folder alone).
  const sim::SynthesizedImu imu = s.imu(), imu_again = again.imu();
  REQUIRE(imu_again.samples.size() == ds.imu().size());
  for (std::size_t k = 0; k < ds.imu().size(); k += 41) {
    CHECK(imu_again.samples[k].gyro_rad_s == ds.imu()[k].gyro_rad_s);
    CHECK(imu.samples[k].accel_m_s2 == ds.imu()[k].accel_m_s2);
  }
  StereoImageStream stream(ds);
  StereoImages frame;
  stream.seek(11);
  REQUIRE(stream.next(&frame));
  CHECK(frame.cam0.pixels == again.render(0, 11).pixels);
  CHECK(frame.cam1.pixels == again.render(1, 11).pixels);
  for (int c = 0; c < 2; ++c) CHECK(again.exposure_gain(c, 11) == s.exposure_gain(c, 11));
  // The auto-exposure's steps and the brightness jitter are read back, and give the same gains.
  const sim::AutoExposureOptions &ae = s.preset().auto_exposure, &ae_again = again.preset().auto_exposure;
  CHECK(ae.update_frames == 3);
  CHECK(ae_again.update_frames == ae.update_frames);
  CHECK(ae_again.step_rel == ae.step_rel);
  CHECK(ae_again.rate == ae.rate);
  CHECK(again.preset().jitter.light_rel == s.preset().jitter.light_rel);
  CHECK(again.preset().jitter.camera_rel[1] == s.preset().jitter.camera_rel[1]);
  CHECK(s.preset().jitter.body_rel[1] > 0.0);
  CHECK(again.preset().jitter.body_rel[0] == s.preset().jitter.body_rel[0]);
  CHECK(again.preset().jitter.body_rel[1] == s.preset().jitter.body_rel[1]);
  for (int c = 0; c < 2; ++c)
    for (std::size_t f = 0; f < s.frame_times().size(); ++f) {
      CHECK(again.exposure_gain(c, f) == s.exposure_gain(c, f));
      CHECK(again.body_flicker(c, f) == s.body_flicker(c, f));
    }
}

TEST_CASE("Simulator: preset euroc's room encloses the whole trajectory, 1-1.5 m beyond it, whatever window is rendered", "[tools][sim]") {
  sim::SimulationOptions o;
  o.preset = sim::preset("euroc");
  const sim::Simulation start = make(0.0, 1.5, 3, o), later = make(60.0, 1.5, 3, o);
  const sim::Box &a = start.scene().description().room, &b = later.scene().description().room;
  CHECK(a.lo == b.lo);
  CHECK(a.hi == b.hi);
  CHECK(start.scene().description().boxes.size() == later.scene().description().boxes.size());
  // The walls stand 1-1.5 m beyond the body's path (the cameras' centres reach a few cm further).
  Vec3 lo = input().traj.front().T_w_b.translation(), hi = lo;
  for (const StampedPose& p : input().traj) lo = lo.cwiseMin(p.T_w_b.translation()), hi = hi.cwiseMax(p.T_w_b.translation());
  for (int k = 0; k < 2; ++k) {
    CHECK(lo[k] - a.lo[k] > 1.0);
    CHECK(lo[k] - a.lo[k] < 1.5 + 0.15);
    CHECK(a.hi[k] - hi[k] > 1.0);
    CHECK(a.hi[k] - hi[k] < 1.5 + 0.15);
  }
  // Around the window alone (as the other presets, and `--without room`), the two rooms differ.
  o.preset.room_encloses_trajectory = false;
  const sim::Simulation start_w = make(0.0, 1.5, 3, o), later_w = make(60.0, 1.5, 3, o);
  CHECK_FALSE(start_w.scene().description().room.lo == later_w.scene().description().room.lo);
}

TEST_CASE("Simulator: preset euroc's exposure moves in whole steps every 3rd frame, and the brightness jitter has its spread", "[tools][sim]") {
  // 20 s of V1_01 in flight (the metering sees the scene change): no image is rendered.
  sim::SimulationOptions o;
  o.preset = sim::preset("euroc");
  const sim::Simulation s = make(20.0, 20.0, 7, o);
  const sim::AutoExposureOptions& ae = s.preset().auto_exposure;
  const sim::BrightnessJitter& bj = s.preset().jitter;
  const double q = std::log1p(ae.step_rel);
  const std::size_t n = s.frame_times().size();
  REQUIRE(n > 300);
  for (int c = 0; c < 2; ++c) {
    const std::vector<double>& g = s.auto_exposure(c);
    REQUIRE(g.size() == n);
    std::size_t changes = 0;
    for (std::size_t f = 1; f < n; ++f) {
      if (g[f] == g[f - 1]) continue;
      ++changes;
      INFO("camera " << c << ", frame " << f << ": gain " << g[f - 1] << " -> " << g[f]);
      CHECK(f % static_cast<std::size_t>(ae.update_frames) == 0);  // only on the controller's frames
      const double steps = std::log(g[f] / g[f - 1]) / q;
      CHECK(std::abs(steps - std::round(steps)) < 1e-6);  // whole steps of the grid
    }
    INFO("camera " << c << ": " << changes << " exposure changes in " << n << " frames");
    CHECK(changes > 10);
    // The rendered gain is the slow gain, the jitter and the auto-exposure's, each frame.
    for (std::size_t f = 0; f < n; f += 37) CHECK(s.exposure_gain(c, f) == Approx(s.gain(s.frame_times()[f]) * s.jitter(c, f) * g[f]).epsilon(1e-12));
  }
  // The jitter: log-normal with the preset's spread in each camera, correlated by the light's share.
  double m[2] = {0, 0}, v[2] = {0, 0}, cov = 0;
  for (std::size_t f = 0; f < n; ++f)
    for (int c = 0; c < 2; ++c) m[c] += std::log(s.jitter(c, f)) / static_cast<double>(n);
  for (std::size_t f = 0; f < n; ++f) {
    const double a = std::log(s.jitter(0, f)) - m[0], b = std::log(s.jitter(1, f)) - m[1];
    v[0] += a * a / static_cast<double>(n), v[1] += b * b / static_cast<double>(n), cov += a * b / static_cast<double>(n);
  }
  for (int c = 0; c < 2; ++c) {
    const double expected = std::hypot(bj.light_rel, bj.camera_rel[c]);
    INFO("camera " << c << ": jitter std " << std::sqrt(v[c]) << ", preset " << expected << " over " << n << " frames");
    CHECK(std::sqrt(v[c]) == Approx(expected).epsilon(0.12));
  }
  const double corr = cov / std::sqrt(v[0] * v[1]);
  const double expected_corr = bj.light_rel * bj.light_rel / (std::hypot(bj.light_rel, bj.camera_rel[0]) * std::hypot(bj.light_rel, bj.camera_rel[1]));
  INFO("correlation " << corr << ", preset " << expected_corr);
  CHECK(std::abs(corr - expected_corr) < 0.15);
  // The vehicle body's flicker: log-normal with the preset's spread, in cam1 only (the real cam0's
  // corner of the body does not flicker).
  double bm = 0, bv = 0;
  for (std::size_t f = 0; f < n; ++f) {
    CHECK(s.body_flicker(0, f) == 1.0);
    bm += std::log(s.body_flicker(1, f)) / static_cast<double>(n);
  }
  for (std::size_t f = 0; f < n; ++f) bv += std::pow(std::log(s.body_flicker(1, f)) - bm, 2) / static_cast<double>(n);
  INFO("body flicker std " << std::sqrt(bv) << ", preset " << bj.body_rel[1]);
  CHECK(bj.body_rel[1] > 0.0);
  CHECK(std::sqrt(bv) == Approx(bj.body_rel[1]).epsilon(0.12));
  // A stream of its own: uncorrelated with cam1's jitter.
  double bc = 0;
  for (std::size_t f = 0; f < n; ++f) bc += (std::log(s.body_flicker(1, f)) - bm) * (std::log(s.jitter(1, f)) - m[1]) / static_cast<double>(n);
  INFO("correlation of the body's flicker with cam1's jitter " << bc / std::sqrt(bv * v[1]));
  CHECK(std::abs(bc / std::sqrt(bv * v[1])) < 0.15);
  // It reaches the metering: cam1's exposure is another without it, cam0's the same.
  {
    sim::SimulationOptions still = o;
    still.preset.jitter.body_rel[1] = 0.0;
    const sim::Simulation t = make(20.0, 20.0, 7, still);
    CHECK(t.auto_exposure(0) == s.auto_exposure(0));
    CHECK(t.auto_exposure(1) != s.auto_exposure(1));
  }
  // Without the steps (the ablation: the continuous controller of the other presets, its rate too),
  // the exposure follows the metering on every frame.
  o.preset.auto_exposure.update_frames = 1;
  o.preset.auto_exposure.step_rel = 0.0;
  o.preset.auto_exposure.rate = sim::AutoExposureOptions{}.rate;
  const sim::Simulation smooth = make(20.0, 3.0, 7, o);
  const std::vector<double>& g = smooth.auto_exposure(0);
  std::size_t unchanged = 0;
  for (std::size_t f = 1; f < g.size(); ++f) unchanged += g[f] == g[f - 1];
  CHECK(unchanged == 0);
}

TEST_CASE("Simulator: the vehicle's body hides the bottom of cam1 in the images and in the truth", "[tools][sim]") {
  // Preset euroc's body, fitted to the real V1_01 frames: about 6% of cam1's image (its bottom) and
  // 1% of cam0's (the bottom-right corner), 5-20 cm from the lenses (the renderer draws it
  // with its own radiances, so that they tell its pixels).
  sim::SimulationOptions o;
  o.preset = sim::preset("euroc");
  const sim::Simulation s = make(12.0, 1.0, 5, o);
  const sim::VehicleBody& vb = s.preset().vehicle_body;
  REQUIRE(vb.enabled());
  const int64_t t = s.frame_times()[3];
  std::vector<float> radiance, range;
  double share[2] = {0.0, 0.0};
  for (int c = 0; c < 2; ++c) {
    s.render_sharp(c, t, &radiance, &range);
    const int w = s.camera(c).model->width(), h = s.camera(c).model->height();
    std::size_t body = 0, agree = 0;
    for (int y = 0; y < h; y += 4)
      for (int x = 0; x < w; x += 4) {
        const std::size_t i = static_cast<std::size_t>(y * w + x);
        const bool on_body = range[i] > 0.0f && (radiance[i] == static_cast<float>(vb.radiance) || radiance[i] == static_cast<float>(vb.rim_radiance));
        body += on_body;
        // The truth API sees no world point where the renderer drew the body, and one where it drew
        // the world.
        if (range[i] > 0.0f) agree += on_body == !s.point_at(c, t, Vec2(x, y)).has_value();
        else ++agree;
      }
    const std::size_t n = static_cast<std::size_t>(((w + 3) / 4) * ((h + 3) / 4));
    share[c] = static_cast<double>(body) / static_cast<double>(n);
    CHECK(agree == n);
  }
  CHECK(share[1] > 0.04);
  CHECK(share[1] < 0.09);
  CHECK(share[0] > 0.004);
  CHECK(share[0] < 0.02);
  // The rendered body follows its flicker in cam1, the scene around it the exposure gain alone: the
  // same frame against the same simulation without the flicker (whose auto-exposure differs), at the
  // frame of 0-9 whose flicker is farthest from 1. The body's inner pixels (not the rim, 3 px from the
  // scene), the scene's pixels, both unclipped. In cam0, whose body does not flicker, both the gain's.
  {
    sim::SimulationOptions still = o;
    still.preset.jitter.body_rel[1] = 0.0;
    const sim::Simulation steady = make(12.0, 1.0, 5, still);
    std::size_t f = 0;
    for (std::size_t i = 1; i < 10; ++i)
      if (std::abs(std::log(s.body_flicker(1, i))) > std::abs(std::log(s.body_flicker(1, f)))) f = i;
    INFO("frame " << f << ": cam1's body flicker " << s.body_flicker(1, f));
    REQUIRE(std::abs(std::log(s.body_flicker(1, f))) > 0.015);
    for (int c = 0; c < 2; ++c) {
      s.render_sharp(c, s.frame_times()[f], &radiance, &range);
      const GrayImage ia = s.render(c, f), ib = steady.render(c, f);
      const int w = s.camera(c).model->width(), h = s.camera(c).model->height();
      double body_a = 0, body_b = 0, scene_a = 0, scene_b = 0;
      std::size_t n_body = 0, n_scene = 0;
      for (int y = 3; y < h - 3; ++y)
        for (int x = 3; x < w - 3; ++x) {
          const std::size_t i = static_cast<std::size_t>(y * w + x);
          if (ia.pixels[i] >= 250 || ib.pixels[i] >= 250 || ia.pixels[i] < 10 || range[i] <= 0.0f) continue;
          bool inner = true;  // the body's own radiance over a 7 x 7 neighbourhood
          for (int dy = -3; dy <= 3 && inner; ++dy)
            for (int dx = -3; dx <= 3 && inner; ++dx) {
              const std::size_t k = static_cast<std::size_t>((y + dy) * w + x + dx);
              inner = range[k] > 0.0f && radiance[k] == static_cast<float>(vb.radiance);
            }
          if (inner) {
            body_a += ia.pixels[i], body_b += ib.pixels[i], ++n_body;
          } else if (radiance[i] != static_cast<float>(vb.radiance) && radiance[i] != static_cast<float>(vb.rim_radiance)) {
            scene_a += ia.pixels[i], scene_b += ib.pixels[i], ++n_scene;
          }
        }
      INFO("camera " << c << ": " << n_body << " inner body pixels, " << n_scene << " of the scene");
      REQUIRE(n_body > 300);
      REQUIRE(n_scene > 100000);
      const double gain = s.exposure_gain(c, f) / steady.exposure_gain(c, f);
      CHECK(scene_a / scene_b == Approx(gain).epsilon(0.002));
      CHECK(body_a / body_b == Approx(gain * s.body_flicker(c, f)).epsilon(0.004));
    }
  }
  // What cam0 sees in its lower part and cam1 would see inside its image: hidden from cam1 by the
  // body for some of it, and visible to cam1 without the body.
  o.preset.vehicle_body = {};
  const sim::Simulation plain = make(12.0, 1.0, 5, o);
  int in_image = 0, hidden = 0, visible_without = 0;
  for (int y = 300; y < 480; y += 6)
    for (int x = 8; x < 744; x += 6) {
      const auto X = s.point_at(0, t, Vec2(x, y));
      if (!X || !s.project(1, t, X->p_w, false)) continue;
      ++in_image;
      if (s.project(1, t, X->p_w)) continue;
      ++hidden;
      const auto X0 = plain.point_at(0, t, Vec2(x, y));  // the same scene and rig without the body
      visible_without += X0 && (X0->p_w - X->p_w).norm() < 1e-9 && plain.project(1, t, X0->p_w).has_value();
    }
  CHECK(in_image > 1000);
  CHECK(hidden > 100);
  CHECK(visible_without > 0.9 * hidden);
  CHECK(plain.point_at(1, t, Vec2(376, 475)).has_value());
  CHECK_FALSE(s.point_at(1, t, Vec2(376, 475)).has_value());
}

TEST_CASE("Simulator: the IMU errors are what the record says: sensor matrices, time offset, bias instability", "[tools][sim]") {
  sim::SimulationOptions o;
  o.preset = sim::preset("euroc");
  const sim::Simulation s = make(20.0, 30.0, 3, o);
  const Vec3 g(0, 0, -9.81);
  // Noise-free: measured = M * (the motion at stamp + offset) + the constant initial biases.
  const sim::SynthesizedImu ideal = s.imu(false);
  const Vec3 bg = ideal.truth.front().b_g, ba = ideal.truth.front().b_a;
  double worst_g = 0.0, worst_a = 0.0;
  for (std::size_t k = 0; k < ideal.samples.size(); k += 101) {
    const ImuSample m = s.motion().imu(ideal.samples[k].t_ns + s.imu_time_offset_ns(), g);
    worst_g = std::max(worst_g, (ideal.samples[k].gyro_rad_s - (s.gyro_matrix() * m.gyro_rad_s + bg)).norm());
    worst_a = std::max(worst_a, (ideal.samples[k].accel_m_s2 - (s.accel_matrix() * m.accel_m_s2 + ba)).norm());
  }
  CHECK(worst_g < 1e-12);
  CHECK(worst_a < 1e-12);
  // The matrices have the preset's spread: 6 scale draws (both diagonals) and 12 misalignment draws
  // (the off-diagonals), their rms within a factor 2.5 of the sigma.
  const auto& e = s.preset().imu_errors;
  const Mat3 Dg = s.gyro_matrix() - Mat3::Identity(), Da = s.accel_matrix() - Mat3::Identity();
  const double scale_rms = std::sqrt((Dg.diagonal().squaredNorm() + Da.diagonal().squaredNorm()) / 6.0);
  const double off_rms = std::sqrt((Dg.squaredNorm() - Dg.diagonal().squaredNorm() + Da.squaredNorm() - Da.diagonal().squaredNorm()) / 12.0);
  CHECK(scale_rms > e.gyro_scale / 2.5);
  CHECK(scale_rms < e.gyro_scale * 2.5);
  CHECK(off_rms > e.gyro_misalignment_deg * M_PI / 180.0 / 2.5);
  CHECK(off_rms < e.gyro_misalignment_deg * M_PI / 180.0 * 2.5);
  // The instability: the true bias wanders about its start by the preset's std (tau 1 s over 30 s:
  // about 90 independent values over the three axes; the walk adds 1e-4 rad/s at most).
  const sim::SynthesizedImu noisy = s.imu(true);
  Vec3 mean = Vec3::Zero();
  for (const auto& t : noisy.truth) mean += t.b_g;
  mean /= static_cast<double>(noisy.truth.size());
  double sq = 0.0;
  for (const auto& t : noisy.truth) sq += (t.b_g - mean).squaredNorm();
  const double std_g = std::sqrt(sq / (3.0 * static_cast<double>(noisy.truth.size())));
  INFO("gyro bias std over 30 s " << std_g << " rad/s, preset " << e.gyro_instability_rad_s);
  CHECK(std_g > 0.6 * e.gyro_instability_rad_s);
  CHECK(std_g < 1.3 * e.gyro_instability_rad_s);
}

TEST_CASE("Simulator: a damaged euroc record is an error naming the file, not a crash", "[tools][sim]") {
  const fs::path dir = kTmp / "sim_euroc_bad";
  const sim::Simulation made = written(dir, "euroc", 12.0, 1.0, 5);
  const fs::path record = dir / "mav0" / "sim" / "scene.yaml";
  const std::string good = read_bytes(record);
  CHECK(good.find("format_version: 10") != std::string::npos);  // older readers refuse it
  auto erase = [](std::string* text, const std::string& part) {
    const std::size_t at = text->find(part);
    REQUIRE(at != std::string::npos);
    text->erase(at, part.size());
  };
  // The record as version 9 wrote it: no flicker of the vehicle's body.
  std::string good9 = good;
  const std::size_t body_rel = good9.find(", body_rel: [");
  REQUIRE(body_rel != std::string::npos);
  good9.erase(body_rel, good9.find(']', body_rel) + 1 - body_rel);
  good9.replace(good9.find("format_version: 10"), 18, "format_version: 9");
  // As version 7 wrote it: no vignetting centres either.
  std::string good7 = good9;
  const std::string centres = "  vignetting_centre_px: [[0, 0], [14, -12]]\n";
  REQUIRE(made.preset().vignetting_centre_px[1][0] == 14.0);
  erase(&good7, centres);
  good7.replace(good7.find("format_version: 9"), 17, "format_version: 7");
  // As version 6 wrote it: no room around the whole trajectory, no floor tape either.
  std::string good6 = good7;
  erase(&good6, "  room_encloses_trajectory: true\n");
  erase(&good6, ", marking_tape_share: 1");
  good6.replace(good6.find("format_version: 7"), 17, "format_version: 6");
  auto damaged_from = [&](const std::string& base, const std::string& from, const std::string& to) {
    std::string text = base;
    const std::size_t at = text.find(from);
    REQUIRE(at != std::string::npos);
    text.replace(at, from.size(), to);
    std::ofstream(record, std::ios::binary) << text;
  };
  auto damaged = [&](const std::string& from, const std::string& to) { damaged_from(good, from, to); };
  auto damaged6 = [&](const std::string& from, const std::string& to) { damaged_from(good6, from, to); };
  auto erase_line = [](std::string* text, const std::string& key) {
    const std::size_t a = text->find(key), b = text->find('\n', a);
    REQUIRE(a != std::string::npos);
    text->erase(a, b - a + 1);
  };
  damaged("focal_scale: [", "focal_scale: [0, ");  // 3 numbers
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("focal_scale"));
  damaged("focal_scale: [", "focal_scale: [0.01, 1] #");  // a focal length of 1%
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("focal scale"));
  damaged("time_offset_ns: ", "time_offset_ns: 9000000000 #");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("time offset"));
  damaged("gyro_matrix: [", "gyro_matrix: [.nan, ");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml"));
  damaged("semi_v_b: [", "semi_v_b: [1, 0, 0] #");  // not orthogonal to semi_u_b
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("vehicle body"));
  damaged("center_b: [", "center_b: [0, ");  // 4 numbers
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("center_b"));
  damaged("rim_radiance: ", "rim_radiance: -1 #");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("vehicle body"));
  damaged("edge_samples: 3", "edge_samples: 99");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("pixel-area"));
  damaged("anisotropic_samples: 4", "anisotropic_samples: many");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("anisotropic_samples"));
  damaged("edge_radiance_step: ", "edge_radiance_step: -");  // a negative step
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("pixel-area"));
  damaged("format_version: 10", "format_version: 11");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("unsupported format_version 11"));
  // Version 9 had no flicker of the body; a version-9 record loads as it was, without it.
  damaged("format_version: 10", "format_version: 9");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'body_rel' needs format_version 10"));
  {
    const std::size_t at = good.find("body_rel: [");
    REQUIRE(at != std::string::npos);
    const std::string list = good.substr(at, good.find(']', at) + 1 - at);  // body_rel: [0, 0.0175...]
    damaged(list, "body_rel: [0]");
    CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'body_rel' must be a list of 2 numbers"));
    damaged(list, "body_rel: [0, 0.7]");
    CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("flicker"));
  }
  std::vector<std::uint8_t> v9_cam1;  // cam1's frame 2 as a version-9 record renders it: the reference for versions 8 and 7
  {
    std::ofstream(record, std::ios::binary) << good9;
    const sim::Simulation v9 = sim::Simulation::load(dir);
    CHECK(v9.preset().jitter.body_rel[1] == 0.0);
    CHECK(v9.body_flicker(1, 2) == 1.0);
    CHECK(v9.render(0, 2).pixels == made.render(0, 2).pixels);  // cam0's body does not flicker
    v9_cam1 = v9.render(1, 2).pixels;
    CHECK(v9_cam1 != made.render(1, 2).pixels);
  }
  // Version 7 had no vignetting centres; a version-7 record loads as it was, centred.
  damaged_from(good9, "format_version: 9", "format_version: 7");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'vignetting_centre_px' needs format_version 8"));
  damaged("vignetting_centre_px: [[0, 0], [14, -12]]", "vignetting_centre_px: [[0, 0], [14]]");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("two pairs of numbers"));
  damaged("vignetting_centre_px: [[0, 0], [14, -12]]", "vignetting_centre_px: [[0, 0], [300, -12]]");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("within 100 px"));
  {
    // Version 8 has the same keys, with the preset's centre of then: read as it is.
    std::string v8 = good9;
    v8.replace(v8.find("format_version: 9"), 17, "format_version: 8");
    v8.replace(v8.find("[[0, 0], [14, -12]]"), 19, "[[0, 0], [30, -7]]");
    std::ofstream(record, std::ios::binary) << v8;
    const sim::Simulation old = sim::Simulation::load(dir);
    CHECK(old.preset().vignetting_centre_px[1][0] == 30.0);
    CHECK(old.preset().vignetting_centre_px[1][1] == -7.0);
    CHECK(old.render(0, 2).pixels == made.render(0, 2).pixels);
    CHECK(old.render(1, 2).pixels != v9_cam1);  // the centre of then, against the same record with today's
  }
  {
    std::ofstream(record, std::ios::binary) << good7;
    const sim::Simulation v7 = sim::Simulation::load(dir);
    CHECK_FALSE(v7.preset().vignetting_displaced());
    CHECK(v7.preset().room_encloses_trajectory);
    // Rendered centred: cam0 as before, cam1 not (its centre is displaced in the version-9 record).
    CHECK(v7.render(0, 2).pixels == made.render(0, 2).pixels);
    CHECK(v7.render(1, 2).pixels != v9_cam1);
  }
  // Version 6 had neither the room around the whole trajectory nor the tape.
  damaged_from(good7, "format_version: 7", "format_version: 6");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'room_encloses_trajectory' needs format_version 7"));
  {
    std::string tape_in_v6 = good6;
    tape_in_v6.replace(tape_in_v6.find("marking_contrast_max: "), 22, "marking_tape_share: 1, marking_contrast_max: ");
    std::ofstream(record, std::ios::binary) << tape_in_v6;
    CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'marking_tape_share' needs format_version 7"));
    // A version-6 record loads as it was: its room (in the record) around the window, no tape.
    std::ofstream(record, std::ios::binary) << good6;
    const sim::Simulation old = sim::Simulation::load(dir);
    CHECK_FALSE(old.preset().room_encloses_trajectory);
    CHECK(old.scene().description().materials.marking_tape_share == 0.0);
    CHECK(old.scene().description().room.lo == made.scene().description().room.lo);
  }
  {
    // A version-5 record has the same keys as 6, with the preset's edge step of then (0.15): read as it is.
    std::string v5 = good6;
    v5.replace(v5.find("format_version: 6"), 17, "format_version: 5");
    const std::string step = "edge_radiance_step: 0.050000000000000003";
    REQUIRE(v5.find(step) != std::string::npos);
    v5.replace(v5.find(step), step.size(), "edge_radiance_step: 0.14999999999999999");
    std::ofstream(record, std::ios::binary) << v5;
    const sim::Simulation old = sim::Simulation::load(dir);
    CHECK(old.scene().description().materials.markings());
    CHECK(old.preset().photometric.edge_radiance_step == 0.15);
    const int64_t t = made.frame_times()[3];
    CHECK(old.T_w_c(1, t).translation() == made.T_w_c(1, t).translation());
  }
  damaged6("format_version: 6", "format_version: 4");  // with the layout and the markings: inconsistent
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'layout' needs format_version 5"));
  {
    std::string v4_with_markings = good6;
    erase_line(&v4_with_markings, "  layout: {");
    v4_with_markings.replace(v4_with_markings.find("format_version: 6"), 17, "format_version: 4");
    std::ofstream(record, std::ios::binary) << v4_with_markings;
    CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'markings' need format_version 5"));
    std::string markings_alone = good6;
    erase_line(&markings_alone, "  materials: {");
    std::ofstream(record, std::ios::binary) << markings_alone;
    CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'markings' need 'materials'"));
  }
  damaged("floor_m2_per_box: 12", "floor_m2_per_box: -12");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("floor_m2_per_box must be a positive number"));
  damaged("marking_max_m: 0.59999999999999998", "marking_max_m: 1e9");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("scene markings out of range"));
  damaged("marking_share: 0.8", "marking_share: 1.5");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("scene markings out of range"));
  damaged("marking_contrast_max: ", "was_marking_contrast_max: ");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("marking_contrast_max"));
  damaged("marking_tape_share: 1", "marking_tape_share: -1");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("scene markings out of range"));
  damaged6("format_version: 6", "format_version: 3");  // with the exposure steps and the jitter: inconsistent
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("need format_version 4"));
  damaged("update_frames: 3", "update_frames: 0");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("update_frames"));
  damaged("light_rel: ", "light_rel: 0.5, was_light_rel: ");
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("jitter"));
  auto as_v4 = [&](std::string text) {
    // The record as version 4 wrote it: no layout, no markings.
    erase_line(&text, "  layout: {");
    erase_line(&text, "  markings: {");
    text.replace(text.find("format_version: 6"), 17, "format_version: 4");
    return text;
  };
  {
    // A version-4 record (before the markings and the layout) still rebuilds its truth, without markings.
    std::ofstream(record, std::ios::binary) << as_v4(good6);
    const sim::Simulation old = sim::Simulation::load(dir);
    CHECK_FALSE(old.scene().description().materials.markings());
    CHECK(old.scene().description().boxes.size() == made.scene().description().boxes.size());
    const int64_t t = made.frame_times()[3];
    CHECK(old.T_w_c(1, t).translation() == made.T_w_c(1, t).translation());
  }
  auto without_steps = [&](std::string text) {
    // The record as version 3 wrote it: no steps in auto_exposure, no jitter.
    text = as_v4(text);
    const std::size_t a = text.find(", update_frames: "), b = text.find('}', a);
    REQUIRE(a != std::string::npos);
    text.erase(a, b - a);
    erase_line(&text, "  jitter: {");
    return text;
  };
  // A record of version 4 or later must say how its exposure steps.
  std::ofstream(record, std::ios::binary) << without_steps(good6);
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("update_frames"));
  {
    // A version-3 record (before the exposure steps and the jitter) loads with the continuous
    // auto-exposure it was rendered with.
    std::string v3 = without_steps(good6);
    v3.replace(v3.find("format_version: 4"), 17, "format_version: 3");
    std::ofstream(record, std::ios::binary) << v3;
    const sim::Simulation old = sim::Simulation::load(dir);
    CHECK(old.preset().auto_exposure.update_frames == 1);
    CHECK(old.preset().auto_exposure.step_rel == 0.0);
    CHECK(!old.preset().jitter.any());
    CHECK(old.jitter(1, 2) == 1.0);
  }
  {
    // A version-2 record (before the pixel area and the isotropic grain) still rebuilds its truth.
    std::string v2 = without_steps(good6);
    v2.replace(v2.find("format_version: 4"), 17, "format_version: 2");
    std::ofstream(record, std::ios::binary) << v2;
    CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("'pixel_area' needs format_version 3"));
    erase_line(&v2, "  pixel_area: {");
    std::ofstream(record, std::ios::binary) << v2;
    CHECK(sim::Simulation::record_format_version(dir) == 2);
    const sim::Simulation old = sim::Simulation::load(dir);
    CHECK(old.preset().photometric.edge_samples == 0);
    const int64_t t = made.frame_times()[3];
    CHECK(old.T_w_c(1, t).translation() == made.T_w_c(1, t).translation());
    const auto p = made.point_at(0, t, Vec2(300.5, 200.5));
    REQUIRE(p);
    CHECK(old.project(1, t, p->p_w) == made.project(1, t, p->p_w));
  }
  // The steps are read back, not left at their defaults.
  damaged("edge_radiance_step: 0.050000000000000003, edge_depth_step: 0.029999999999999999", "edge_radiance_step: 0.5, edge_depth_step: 0.25");
  {
    const sim::Simulation s2 = sim::Simulation::load(dir);
    CHECK(s2.preset().photometric.edge_radiance_step == 0.5);
    CHECK(s2.preset().photometric.edge_depth_step == 0.25);
  }
  // Not a map at all: both readers name the file.
  std::ofstream(record, std::ios::binary) << "just a line of text\n";
  CHECK_THROWS_WITH(sim::Simulation::load(dir), Catch::Contains("scene.yaml") && Catch::Contains("not a simulation record"));
  CHECK_THROWS_WITH(sim::Simulation::record_format_version(dir), Catch::Contains("scene.yaml") && Catch::Contains("not a simulation record"));
  std::ofstream(record, std::ios::binary) << good;
  CHECK_NOTHROW(sim::Simulation::load(dir));
}

TEST_CASE("Simulator: the presets without the euroc causes keep the bytes they had before it", "[tools][sim]") {
  // Checksums (sum of byte x (index mod 65521 + 1), plus the length) of a folder written by the
  // simulator before preset euroc existed (commit 88c1035: sulvio simulate --start 10 --seconds 1.5
  // --seed 4 --preset hard), over the decoded pixels of every image and the text files.
  auto checksum = [](const std::string& b) {
    std::uint64_t h = 0;
    for (std::size_t i = 0; i < b.size(); ++i) h += static_cast<std::uint64_t>(static_cast<unsigned char>(b[i])) * (i % 65521 + 1);
    return h + b.size();
  };
  const fs::path dir = kTmp / "sim_golden";
  const sim::Simulation s = written(dir, "hard", 10.0, 1.5, 4);
  REQUIRE(s.frame_times().size() == 31);
  std::uint64_t pixels = 0;
  for (int cam = 0; cam < 2; ++cam)
    for (std::size_t f = 0; f < s.frame_times().size(); ++f) {
      const GrayImage im = s.render(cam, f);
      pixels += checksum(std::string(im.pixels.begin(), im.pixels.end()));
    }
  CHECK(pixels == 51138118394178ULL);
  const fs::path m = dir / "mav0";
  CHECK(checksum(read_bytes(m / "imu0" / "data.csv")) == 47140326793ULL);
  CHECK(checksum(read_bytes(m / "state_groundtruth_estimate0" / "data.csv")) == 108116903365ULL);
  CHECK(checksum(read_bytes(m / "sim" / "scene.yaml")) == 1594172798ULL);
  CHECK(checksum(read_bytes(m / "sim" / "spline.txt")) == 1393892742ULL);
}
