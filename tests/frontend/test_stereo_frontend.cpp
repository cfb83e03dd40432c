// The stereo frontend on a simulated sequence scored with the simulator's truth API (accuracy bounds
// that fail when tracking, stereo matching or the gyro prediction is broken), on real EuRoC frames,
// and across a corrupt image.
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>

#include "common/numeric.hpp"
#include "sim/simulation.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/frontend/image_stream.hpp"
#include "patch_refiner.hpp"
#include "sulvio/frontend/stereo_frontend.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {

const fs::path kData = SULVIO_DATA_DIR;

double median(std::vector<double> v) {
  REQUIRE(!v.empty());
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

struct Score {
  double track_median = 0, stereo_median = 0, bad_step_fraction = 0, mean_stereo = 0, mean_ms = 0;
  double ransac_rejected_fraction = 0, stereo_wrong_fraction = 0;
  std::size_t steps = 0;
  std::size_t stereo_matches = 0, stereo_right_to_left = 0;  ///< totals over the frames
};

/// Run the frontend over frames of a simulation, the gyro rotation taken from the truth (optionally
/// perturbed), and score it as `sulvio track` does.
Score run(const sim::Simulation& s, std::size_t frames, bool gyro, const FrontendOptions& fo = {}, bool transpose_rotation = false) {
  StereoFrontend fe(s.camera(0), s.camera(1), fo);
  std::map<std::uint64_t, Vec3> X;
  std::map<std::uint64_t, std::pair<Vec2, Vec2>> last;
  std::vector<double> track_err, stereo_err;
  std::size_t steps = 0, bad = 0, tracked = 0, rejected = 0, stereo_total = 0, stereo_wrong = 0, matches_total = 0, right_to_left_total = 0;
  double stereo = 0, ms = 0;
  std::map<std::uint64_t, std::size_t> born;  // id -> frame of detection
  for (std::size_t f = 0; f < frames; ++f) {
    const int64_t t = s.frame_times()[f];
    std::optional<Mat3> R;
    if (gyro && f > 0) R = (s.T_w_c(0, s.frame_times()[f - 1]).so3().inverse() * s.T_w_c(0, t).so3()).matrix();
    if (R && transpose_rotation) R = R->transpose().eval();
    const FrameRecord rec = fe.process(t, s.render(0, f), s.render(1, f), R);
    tracked += rec.tracked + rec.rejected_ransac;
    rejected += rec.rejected_ransac;
    stereo += static_cast<double>(rec.stereo_matches);
    matches_total += rec.stereo_matches, right_to_left_total += rec.stereo_lr;
    ms += rec.timings.total_ms;
    std::map<std::uint64_t, std::pair<Vec2, Vec2>> next;
    for (const FeatureObservation& o : rec.features) {
      CHECK(std::isfinite(o.quality[QualitySignal::kDetectorScore]));
      // Age: frames since this id was detected, counted here, not by the frontend.
      if (o.age == 0) born[o.id] = f;
      CHECK((born.count(o.id) && o.age == static_cast<int>(f - born[o.id])));
      CHECK(o.quality[QualitySignal::kTrackAge] == o.age);
      CHECK(std::isfinite(o.quality[QualitySignal::kStereoEpipolarError]) == o.stereo);
      if (o.age == 0) {
        if (const auto p = s.feature_point(0, t, o.px0)) {
          X[o.id] = *p;
          next[o.id] = {o.px0, s.project(0, t, *p, false).value_or(o.px0)};
        }
      } else if (X.count(o.id) && last.count(o.id)) {
        const auto uv = s.project(0, t, X[o.id]);
        ++steps;
        if (!uv || ((o.px0 - last[o.id].first) - (*uv - last[o.id].second)).norm() > 1.0) ++bad;
        if (uv) {
          track_err.push_back((*uv - o.px0).norm());
          next[o.id] = {o.px0, *uv};
        }
      }
      if (o.stereo) {
        // Hidden in cam1, or more than 2 px off, is a wrong match.
        ++stereo_total;
        const auto p = s.feature_point(0, t, o.px0);
        const auto uv1 = p ? s.project(1, t, *p) : std::nullopt;
        if (uv1) stereo_err.push_back((*uv1 - o.px1).norm());
        if (!uv1 || (*uv1 - o.px1).norm() > 2.0) ++stereo_wrong;
      }
      // Normalized coordinates are the undistorted pixels: the forward model takes them back.
      Vec2 px;
      REQUIRE(s.camera(0).model->project(o.xy0.homogeneous(), &px));
      CHECK((px - o.px0).norm() < 1e-6);
    }
    last.swap(next);
  }
  Score sc;
  sc.track_median = median(track_err);
  sc.stereo_median = median(stereo_err);
  sc.bad_step_fraction = static_cast<double>(bad) / static_cast<double>(std::max<std::size_t>(steps, 1));
  sc.mean_stereo = stereo / static_cast<double>(frames);
  sc.mean_ms = ms / static_cast<double>(frames);
  sc.steps = steps;
  sc.stereo_matches = matches_total, sc.stereo_right_to_left = right_to_left_total;
  sc.ransac_rejected_fraction = static_cast<double>(rejected) / static_cast<double>(std::max<std::size_t>(tracked, 1));
  sc.stereo_wrong_fraction = static_cast<double>(stereo_wrong) / static_cast<double>(std::max<std::size_t>(stereo_total, 1));
  return sc;
}

sim::Simulation simulation(const char* preset, double start_s) {
  std::vector<std::size_t> lines;
  const fs::path gt = kData / "euroc" / "V1_01_easy" / "groundtruth_official.txt";
  sim::SimulationOptions o;
  o.start_s = start_s;
  o.seconds = 2.1;
  o.seed = 4;
  o.preset = sim::preset(preset);
  return sim::Simulation::create(read_trajectory(gt, &lines), gt, lines, kData / "euroc" / "calibration", o);
}

/// The frontend with options o over the 16 bundled real V1_01 frames (5 Hz), each record to `each`.
template <typename F>
void over_real_frames(const FrontendOptions& o, F each) {
  const EurocDataset ds = EurocDataset::open(kData / "euroc" / "V1_01_real_5hz");
  StereoFrontend fe(ds.cam0(), ds.cam1(), o);
  StereoImageStream stream(ds);
  StereoImages im;
  while (stream.next(&im)) each(fe.process(im.t_ns, im.cam0, im.cam1));
}

}  // namespace

TEST_CASE("Frontend on the simulator: tracking and stereo against the truth", "[frontend][sim]") {
  const sim::Simulation s = simulation("easy", 20.0);
  set_frontend_threads(1);
  const Score with_gyro = run(s, 40, true);
  INFO("easy, 40 frames: temporal median " << with_gyro.track_median << " px, stereo median " << with_gyro.stereo_median
                                            << " px, wrong steps " << 100 * with_gyro.bad_step_fraction << "%, stereo matches "
                                            << with_gyro.mean_stereo << ", " << with_gyro.mean_ms << " ms/frame");
  WARN("frontend, simulated easy: temporal median " << with_gyro.track_median << " px, stereo " << with_gyro.stereo_median
                                                    << " px, wrong steps " << 100 * with_gyro.bad_step_fraction << "%, "
                                                    << with_gyro.mean_stereo << " stereo matches");
  CHECK(with_gyro.steps > 5000);  // ~190 tracked features x 39 steps at most
  CHECK(with_gyro.ransac_rejected_fraction < 0.05);
  CHECK(with_gyro.stereo_wrong_fraction < 0.08);
  // Broken tracking gives errors of pixels. Without the affine reference-patch alignment this run
  // measured 0.30 px (frame-to-frame KLT drift: 0.21 px even without noise, blur or boxes).
  CHECK(with_gyro.track_median < 0.2);
  CHECK(with_gyro.stereo_median < 0.3);
  CHECK(with_gyro.bad_step_fraction < 0.015);
  CHECK(with_gyro.mean_stereo > 150.0);
  // Without the gyro (5-point RANSAC) the figures stay close.
  const Score no_gyro = run(s, 40, false);
  CHECK(no_gyro.track_median < 0.2);
  CHECK(no_gyro.bad_step_fraction < 0.015);
  // Without the reference-patch alignment the drift is back (the alignment is what keeps it down).
  FrontendOptions plain;
  plain.reference_refinement = false;
  const Score no_refinement = run(s, 40, true, plain);
  WARN("without reference alignment: temporal median " << no_refinement.track_median << " px");
  CHECK(no_refinement.track_median > 1.3 * with_gyro.track_median);
  // A gyro rotation in the wrong direction must show: 2-point RANSAC then rejects good tracks.
  const Score wrong_rotation = run(s, 40, true, {}, true);
  CHECK(wrong_rotation.ransac_rejected_fraction > 5.0 * with_gyro.ransac_rejected_fraction + 0.05);
  // Broken stereo geometry (cam1 swapped for cam0's extrinsic) must show: seeds and the epipolar
  // check are then wrong, and matches collapse.
  sim::SimulationOptions o;
  CameraCalibration wrong = s.camera(1);
  wrong.T_b_c = s.camera(0).T_b_c;
  StereoFrontend broken(s.camera(0), wrong);
  const FrameRecord rec = broken.process(s.frame_times()[0], s.render(0, 0), s.render(1, 0));
  CHECK(rec.stereo_matches < 20);
}

TEST_CASE("Frontend on the simulator's hard preset degrades but still tracks", "[frontend][sim]") {
  const sim::Simulation s = simulation("hard", 60.0);
  const Score sc = run(s, 30, true);
  WARN("frontend, simulated hard: temporal median " << sc.track_median << " px, stereo " << sc.stereo_median << " px, wrong steps "
                                                    << 100 * sc.bad_step_fraction << "%, " << sc.mean_stereo << " stereo matches");
  CHECK(sc.track_median < 1.0);
  CHECK(sc.bad_step_fraction < 0.1);
  CHECK(sc.mean_stereo > 40.0);  // measured 62: low contrast and 15 ms of blur
}

TEST_CASE("Frontend on real EuRoC V1_01 frames", "[frontend][real]") {
  const EurocDataset ds = EurocDataset::open(kData / "euroc" / "V1_01_micro");
  StereoFrontend fe(ds.cam0(), ds.cam1());
  StereoImageStream stream(ds);
  StereoImages im;
  std::vector<FrameRecord> recs;
  GrayImage last_cam0;
  while (stream.next(&im)) {
    recs.push_back(fe.process(im.t_ns, im.cam0, im.cam1));
    last_cam0 = im.cam0;
  }
  REQUIRE(recs.size() == 3);
  CHECK(recs[0].features.size() == 200);
  for (const auto& r : recs) {
    INFO("frame at " << r.t_ns << ": " << r.features.size() << " features, " << r.tracked << " tracked, " << r.stereo_matches << " stereo");
    CHECK(r.stereo_matches >= 100);
  }
  // The MAV is still at the start of V1_01: nearly every feature is tracked, with its id.
  CHECK(recs[2].tracked >= 180);
  std::size_t same = 0;
  for (const auto& a : recs[2].features)
    for (const auto& b : recs[0].features)
      if (a.id == b.id) same += (a.px0 - b.px0).norm() < 1.0;
  CHECK(same >= 150);
  // Every stereo match triangulates (independent midpoint triangulation) in front of both cameras,
  // inside the room (0.3 to 20 m), with rays that nearly meet: their gap, over the depth, within
  // 3 px of angle (the frontend's epipolar gate is 1.5 px).
  const SE3 T_c1_c0 = ds.cam1().T_b_c.inverse() * ds.cam0().T_b_c;
  const double f0 = 458.0;  // cam0's focal length, px
  int checked = 0;
  for (const auto& o : recs[1].features) {
    if (!o.stereo) continue;
    const Vec3 b0 = o.xy0.homogeneous().normalized();
    const Vec3 c1 = T_c1_c0.inverse().translation();  // cam1's centre in cam0
    const Vec3 b1_in_0 = T_c1_c0.so3().inverse() * o.xy1.homogeneous().normalized();
    // Solve d0 b0 - d1 b1 = c1 in least squares.
    Eigen::Matrix<double, 3, 2> M;
    M << b0, -b1_in_0;
    const Vec2 d = M.colPivHouseholderQr().solve(c1);
    CHECK(d.x() > 0.3);
    CHECK(d.x() < 20.0);
    CHECK(d.y() > 0.0);
    const double gap = (d.x() * b0 - (c1 + d.y() * b1_in_0)).norm();
    CHECK(gap / d.x() < 3.0 / f0);
    ++checked;
  }
  CHECK(checked >= 100);
  // The refused stereo matches, one per failure counted: kept features only (their ids among the
  // frame's), and an epipolar failure is beyond the gate by the rig's own epipolar geometry.
  const Mat3 E = hat(T_c1_c0.translation()) * T_c1_c0.so3().matrix();
  Eigen::Matrix<double, 2, 3> J1;
  Vec2 centre;
  REQUIRE(ds.cam1().model->project(Vec3(0, 0, 1), &centre, &J1));
  const double f1 = std::sqrt(std::abs(J1(0, 0) * J1(1, 1)));  // pixels per normalized unit at cam1's axis
  std::size_t epipolar_seen = 0;
  for (const auto& r : recs) {
    CHECK(r.stereo_failures.size() == r.stereo_lost + r.stereo_lr + r.stereo_epipolar + r.stereo_depth);
    std::size_t epi = 0;
    for (const StereoFailure& sf : r.stereo_failures) {
      const bool kept = std::any_of(r.features.begin(), r.features.end(), [&](const FeatureObservation& o) { return o.id == sf.id && !o.stereo; });
      CHECK(kept);
      if (sf.check != StereoCheck::kEpipolar) continue;
      ++epi;
      Vec2 a, b;
      REQUIRE(ds.cam0().model->undistort_normalized(sf.px0, &a));
      REQUIRE(ds.cam1().model->undistort_normalized(sf.px1, &b));
      const Vec3 line = E * a.homogeneous();
      const double d_px = std::abs(line.dot(b.homogeneous())) / line.head<2>().norm() * f1;
      CHECK(d_px == Approx(sf.epipolar_px).epsilon(1e-6));
      CHECK(d_px > FrontendOptions{}.stereo_max_epipolar_px);
    }
    CHECK(epi == r.stereo_epipolar);
    epipolar_seen += epi;
  }
  CHECK(epipolar_seen > 0);  // the real frames refuse a few (2.3 per frame on the realism table's span, 7.9 before the stereo high-pass)
  // The debug image: both cameras side by side, the features drawn over cam0's pixels.
  const fs::path dbg = fs::path(SULVIO_TEST_TMP) / "frontend_debug.png";
  fs::create_directories(dbg.parent_path());
  fe.write_debug_image(dbg);
  const GrayImage drawn = load_gray_image(dbg);
  REQUIRE(drawn.width == 2 * 752);
  REQUIRE(drawn.height == last_cam0.height);
  std::size_t changed = 0;
  for (int y = 0; y < drawn.height; ++y)
    for (int x = 0; x < last_cam0.width; ++x) changed += std::abs(int(drawn.at(x, y)) - int(last_cam0.at(x, y))) > 30;
  CHECK(changed > 200 * 8);  // 200 markers of a few pixels each
}

TEST_CASE("A tracked feature without a stereo match is re-guessed from its neighbours' disparity", "[frontend][real]") {
  // 16 real V1_01 frames at 5 Hz. From the default depth (3 m; the tape and mats are 1.5-2.5 m away)
  // cam1's KLT starts 8-17 px off and ends on the next alike pattern, frame after frame; from the
  // median disparity of the stereo-matched tracks around it, it starts near the match.
  struct Count {
    std::size_t matches = 0, epipolar = 0, retried = 0, recovered = 0;
  };
  auto run = [](double radius_px) {
    FrontendOptions o;
    o.stereo_guess_radius_px = radius_px;
    Count c;
    std::map<std::uint64_t, bool> stereo_before;
    over_real_frames(o, [&](const FrameRecord& r) {
      c.matches += r.stereo_matches;
      c.epipolar += r.stereo_epipolar;
      std::map<std::uint64_t, bool> now;
      for (const FeatureObservation& f : r.features) {
        now[f.id] = f.stereo;
        const auto it = stereo_before.find(f.id);
        if (it == stereo_before.end() || it->second) continue;
        ++c.retried;  // tracked, without a stereo match in the last frame
        c.recovered += f.stereo;
      }
      stereo_before.swap(now);
    });
    return c;
  };
  const Count off = run(0.0), on = run(FrontendOptions{}.stereo_guess_radius_px);
  INFO("stereo matches " << off.matches << " -> " << on.matches << ", epipolar failures " << off.epipolar << " -> " << on.epipolar
                         << ", re-tried features matched " << off.recovered << " of " << off.retried << " -> " << on.recovered << " of "
                         << on.retried);
  // Measured: 2799 -> 2888 matches, 68 -> 34 epipolar failures; matches of a feature unmatched in
  // the frame before, 18 -> 24 (without the stereo high-pass: 2130 -> 2208, 146 -> 116, 38 -> 43). Once matched, a feature keeps its own disparity in the frames after,
  // so each such match is carried on (the 16 frames' counts are not the retries' alone).
  CHECK(on.matches >= off.matches + 40);
  CHECK(on.epipolar + 15 <= off.epipolar);
  CHECK(on.recovered > off.recovered);
  // Bad options.
  FrontendOptions bad;
  bad.stereo_guess_radius_px = -1.0;
  CHECK_FALSE(bad.is_valid(nullptr));
  bad.stereo_guess_radius_px = 60.0;
  bad.stereo_guess_min_neighbours = 0;
  CHECK_FALSE(bad.is_valid(nullptr));
}

TEST_CASE("Stereo matching on high-passed images finds more matches on the real frames, as close to the epipolar line", "[frontend][real]") {
  // 16 real V1_01 frames at 5 Hz. cam1's brightness over cam0's varies across the real image (it
  // rises by about 0.07 in log from the left edge to the right); with the images' local means removed
  // cam1's KLT no longer slides to where the brightness matches.
  struct Count {
    std::size_t matches = 0, lost = 0, right_to_left = 0;
    std::vector<double> epipolar;
  };
  auto run = [](int highpass_px) {
    FrontendOptions o;
    o.stereo_highpass_px = highpass_px;
    Count c;
    over_real_frames(o, [&](const FrameRecord& r) {
      c.matches += r.stereo_matches, c.lost += r.stereo_lost, c.right_to_left += r.stereo_lr;
      for (const FeatureObservation& f : r.features)
        if (f.stereo) c.epipolar.push_back(f.quality[QualitySignal::kStereoEpipolarError]);
    });
    return c;
  };
  Count off = run(0), on = run(31);
  const double med_off = median(off.epipolar), med_on = median(on.epipolar);
  INFO("stereo matches " << off.matches << " -> " << on.matches << ", KLT lost " << off.lost << " -> " << on.lost << ", right-to-left "
                         << off.right_to_left << " -> " << on.right_to_left << ", median epipolar error " << med_off << " -> " << med_on << " px");
  CHECK(on.matches >= off.matches + off.matches / 5);  // measured 2208 -> 2888 (+31%); KLT lost 358 -> 194, right-to-left 518 -> 84
  CHECK(on.lost + on.right_to_left < (off.lost + off.right_to_left) / 2);
  CHECK(med_on < 1.2 * med_off);
  FrontendOptions bad;
  bad.stereo_highpass_px = 30;  // even
  CHECK_FALSE(bad.is_valid(nullptr));
  bad.stereo_highpass_px = -1;
  CHECK_FALSE(bad.is_valid(nullptr));
}

TEST_CASE("The stereo high-pass keeps the simulated matches, whose cameras differ by no brightness ratio", "[frontend][sim]") {
  // 40 simulated easy frames from 30 s, both cameras vignetted alike. Each pyramid level is filtered
  // with its own box: the pyramid of the filtered base image instead (its coarse levels nearly flat
  // under the 11 px window) measured 5988 matches in all against 6985 without the high-pass (149.7
  // and 174.6 per frame), right-to-left failures 1429 against 508 (35.7 and 12.7); per level, 6956
  // and 520 (173.9 and 13.0).
  const sim::Simulation s = simulation("easy", 30.0);
  set_frontend_threads(1);
  auto run_hp = [&](int highpass_px) {
    FrontendOptions o;
    o.stereo_highpass_px = highpass_px;
    return run(s, 40, false, o);
  };
  const Score off = run_hp(0), on = run_hp(31);
  INFO("stereo matches " << off.stereo_matches << " -> " << on.stereo_matches << ", right-to-left " << off.stereo_right_to_left << " -> "
                         << on.stereo_right_to_left);
  CHECK(static_cast<double>(on.stereo_matches) > 0.96 * static_cast<double>(off.stereo_matches));
  CHECK(static_cast<double>(on.stereo_right_to_left) < 1.5 * static_cast<double>(off.stereo_right_to_left));
}

TEST_CASE("An exposure step between frames is compensated before the temporal KLT", "[frontend][real]") {
  // A real V1_01 frame, then the same frame 1.9% darker (the real frames' step at frame 68 of the
  // 95): nothing moved, so every track should survive. (A static step, scaled pixel by pixel: the
  // case the compensation models exactly; the real frames' own steps are in the realism table.)
  const EurocDataset ds = EurocDataset::open(kData / "euroc" / "V1_01_micro");
  StereoImageStream stream(ds);
  StereoImages im;
  REQUIRE(stream.next(&im));
  auto scaled = [](const GrayImage& g, double k) {
    GrayImage out = g;
    for (auto& p : out.pixels) p = static_cast<std::uint8_t>(std::min(255.0, std::round(p * k)));
    return out;
  };
  struct Result {
    std::size_t lost = 0, tracked = 0;
    double gain = 1.0, gain_same = 1.0;
  };
  auto run = [&](bool compensate) {
    FrontendOptions o;
    o.temporal_gain_compensation = compensate;
    StereoFrontend fe(ds.cam0(), ds.cam1(), o);
    fe.process(im.t_ns, im.cam0, im.cam1, Mat3::Identity());
    const FrameRecord same = fe.process(im.t_ns + 50'000'000, im.cam0, im.cam1, Mat3::Identity());
    const FrameRecord r = fe.process(im.t_ns + 100'000'000, scaled(im.cam0, 0.981), scaled(im.cam1, 0.981), Mat3::Identity());
    return Result{r.rejected_fb, r.tracked, r.temporal_gain, same.temporal_gain};
  };
  const Result off = run(false), on = run(true);
  INFO("KLT losses at the step: " << off.lost << " without, " << on.lost << " with the compensation (gain " << on.gain << ")");
  CHECK(off.gain == 1.0);
  CHECK(on.gain_same == 1.0);  // no change, nothing compensated
  CHECK(on.gain == Approx(0.981).margin(0.002));
  CHECK(on.lost <= 2);
  CHECK(off.lost >= on.lost + 10);  // measured: 20 without, 0 with (the gain measured 0.9808)
  FrontendOptions bad;
  bad.temporal_gain_min_change = -0.01;
  CHECK_FALSE(bad.is_valid(nullptr));
}

namespace {

/// The 7x7 structure tensor's eigenvalues at (x, y), mean per pixel, the window clamped to the image:
/// the detector's corner measure, computed here on its own.
std::pair<double, double> structure_eigenvalues(const GrayImage& im, int x, int y) {
  return test::structure_eigenvalues([&](int u, int v) { return static_cast<double>(im.at(u, v)); }, std::max(1, x - 3), std::min(im.width - 2, x + 3),
                                     std::max(1, y - 3), std::min(im.height - 2, y + 3), true);
}

}  // namespace

TEST_CASE("Straight edges are not taken for corners", "[frontend][real]") {
  const EurocDataset ds = EurocDataset::open(kData / "euroc" / "V1_01_micro");
  // A light beside a plain wall: the left half at 252 DN, the right half a faint grain (a smoothed
  // deterministic noise, +-3 DN), and 3 x 3 squares of a checkerboard (16 px) within one grid cell. Along the edge the
  // corner measure is the grain's alone, as large as anywhere on the wall; across it, the edge's.
  GrayImage im;
  im.width = 752, im.height = 480;
  im.pixels.assign(static_cast<std::size_t>(im.width * im.height), 0);
  std::vector<double> noise(im.pixels.size());
  std::uint64_t state = 12345;
  for (double& v : noise) {
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    v = static_cast<double>(state >> 11) / 9007199254740992.0 - 0.5;
  }
  const int edge_x = 300;
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x) {
      double v = 252.0;
      if (x >= edge_x) {
        double g = 0.0;
        for (int dy = -1; dy <= 1; ++dy)
          for (int dx = -1; dx <= 1; ++dx)
            g += noise[static_cast<std::size_t>(std::clamp(y + dy, 0, im.height - 1) * im.width + std::clamp(x + dx, 0, im.width - 1))];
        v = 120.0 + 12.0 * g;
        if (x >= 580 && x < 628 && y >= 176 && y < 224) v = ((x - 580) / 16 + (y - 176) / 16) % 2 ? 40.0 : 200.0;
      }
      im.pixels[static_cast<std::size_t>(y * im.width + x)] = static_cast<std::uint8_t>(std::lround(v));
    }
  auto detect = [&](double ratio) {
    FrontendOptions o;
    o.min_corner_ratio = ratio;
    StereoFrontend fe(ds.cam0(), ds.cam1(), o);
    return fe.process(0, im, im).features;
  };
  struct Count {
    std::size_t on_edge = 0, on_checker = 0, edge_like = 0;
  };
  auto count = [&](const std::vector<FeatureObservation>& features) {
    Count n;
    for (const FeatureObservation& f : features) {
      const int x = static_cast<int>(std::lround(f.px0.x())), y = static_cast<int>(std::lround(f.px0.y()));
      n.on_edge += std::abs(f.px0.x() - edge_x) < 5.0;
      for (int cx : {596, 612})
        for (int cy : {192, 208}) n.on_checker += std::abs(x - cx) <= 1 && std::abs(y - cy) <= 1;  // its 4 inner corners
      const auto [lo, hi] = structure_eigenvalues(im, x, y);
      n.edge_like += lo < 0.05 * hi;
    }
    return n;
  };
  const Count off = count(detect(0.0)), on = count(detect(FrontendOptions{}.min_corner_ratio));
  INFO("without the ratio: " << off.on_edge << " on the edge, " << off.edge_like << " edge-like; with it: " << on.on_edge << ", " << on.edge_like);
  CHECK(off.on_edge >= 5);  // without the test the edge is where the wall's best "corners" are
  CHECK(off.edge_like >= 5);
  CHECK(on.edge_like == 0);
  CHECK(on.on_edge <= 1);  // one point of the edge where the grain happens to be strong (its ratio 0.055)
  CHECK(on.on_checker == 4);  // the checkerboard's inner corners are kept
  CHECK(off.on_checker == 4);

  // The real frames: no detection of the default frontend is edge-like by the tensor computed here;
  // without the test some are (the window's edge above the padded mats).
  auto real_edge_like = [&](double ratio) {
    FrontendOptions o;
    o.min_corner_ratio = ratio;
    StereoFrontend fe(ds.cam0(), ds.cam1(), o);
    StereoImageStream stream(ds);
    StereoImages frame;
    std::size_t n = 0, detected = 0;
    while (stream.next(&frame))
      for (const FeatureObservation& f : fe.process(frame.t_ns, frame.cam0, frame.cam1).features) {
        if (f.age != 0) continue;
        ++detected;
        const auto [lo, hi] = structure_eigenvalues(frame.cam0, static_cast<int>(f.px0.x()), static_cast<int>(f.px0.y()));
        n += lo < 0.05 * hi;
      }
    INFO(detected << " detections");
    CHECK(detected >= 200);
    return n;
  };
  CHECK(real_edge_like(FrontendOptions{}.min_corner_ratio) == 0);
  CHECK(real_edge_like(0.0) >= 1);

  for (const double r : {1.0, 1.5, -0.1, std::nan("")}) {
    FrontendOptions bad;
    bad.min_corner_ratio = r;
    std::string why;
    CHECK_FALSE(bad.is_valid(&why));
    CHECK_THAT(why, Catch::Contains("min_corner_ratio"));
  }
}

TEST_CASE("Frontend goes on across a corrupt image, and bad options are rejected", "[frontend][io]") {
  const fs::path tmp = fs::path(SULVIO_TEST_TMP) / "frontend_corrupt";
  fs::remove_all(tmp);
  fs::copy(kData / "euroc" / "V1_01_micro", tmp, fs::copy_options::recursive);
  const EurocDataset ds = EurocDataset::open(tmp);
  {
    std::ofstream f(ds.stereo_frames()[1].cam0.path, std::ios::binary | std::ios::trunc);
    f << "not a png";
  }
  StereoFrontend fe(ds.cam0(), ds.cam1());
  StereoImageStream stream(ds);
  StereoImages im;
  REQUIRE(stream.next(&im));
  fe.process(im.t_ns, im.cam0, im.cam1);
  CHECK_THROWS_WITH(stream.next(&im), Catch::Contains("data.csv:3") && Catch::Contains("cannot decode"));
  REQUIRE(stream.next(&im));
  const FrameRecord rec = fe.process(im.t_ns, im.cam0, im.cam1);  // two frames apart: still tracked
  CHECK(rec.tracked >= 150);

  FrontendOptions bad;
  bad.klt_window = 10;
  std::string why;
  CHECK_FALSE(bad.is_valid(&why));
  CHECK_THAT(why, Catch::Contains("klt_window"));
  CHECK_THROWS_AS(StereoFrontend(ds.cam0(), ds.cam1(), bad), std::invalid_argument);
  CHECK(std::string(quality_signal_name(QualitySignal::kTrackAge)) == "track_age");
}

TEST_CASE("Patch alignment recovers a known affine warp, gain and bias", "[frontend][patch]") {
  // A smooth synthetic image and its warped copy: I1(A x + t) = (1 + alpha) I0(x) + beta about (c).
  const int W = 160, H = 120;
  auto pattern = [](double x, double y) {
    return 128.0 + 50.0 * std::sin(0.31 * x + 0.1 * y) * std::cos(0.23 * y - 0.05 * x) + 30.0 * std::sin(0.17 * x * 0.7 + 0.29 * y);
  };
  const Eigen::Matrix2d A = (Eigen::Matrix2d() << 1.04, 0.03, -0.02, 0.97).finished();
  const Vec2 c(80.0, 60.0), t_true(83.37, 58.81);
  const double alpha = 0.08, beta = -6.0;
  std::vector<std::uint8_t> im0(static_cast<std::size_t>(W * H)), im1(im0.size());
  const Eigen::Matrix2d Ai = A.inverse();
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      im0[static_cast<std::size_t>(y * W + x)] = static_cast<std::uint8_t>(std::lround(pattern(x, y)));
      const Vec2 src = c + Ai * (Vec2(x, y) - t_true);  // the template point that lands on (x, y)
      im1[static_cast<std::size_t>(y * W + x)] =
          static_cast<std::uint8_t>(std::clamp(std::lround((1.0 + alpha) * pattern(src.x(), src.y()) + beta), 0L, 255L));
    }
  const detail::ImageView v0{im0.data(), W, H, static_cast<std::size_t>(W)}, v1{im1.data(), W, H, static_cast<std::size_t>(W)};
  detail::PatchTemplate patch;
  REQUIRE(patch.build(v0, static_cast<float>(c.x()), static_cast<float>(c.y()), 7));
  const auto r = patch.align(v1, Eigen::Matrix2d::Identity(), t_true + Vec2(0.8, -0.6), 0.0, 0.0, 30, 1e-4);
  INFO("t " << r.t.transpose() << " (true " << t_true.transpose() << "), A " << r.A << ", gain " << r.alpha << ", bias " << r.beta);
  REQUIRE(r.ok);
  CHECK(r.converged);
  CHECK((r.t - t_true).norm() < 0.02);
  CHECK((r.A - A).norm() < 0.01);
  // Gain and bias trade off against each other over one patch; the brightness mapping they give
  // must match across the patch's range.
  for (const double T : {80.0, 130.0, 180.0}) CHECK((1.0 + r.alpha) * T + r.beta == Approx((1.0 + alpha) * T + beta).margin(1.0));
}

