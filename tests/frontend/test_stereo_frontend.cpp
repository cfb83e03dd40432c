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
  std::size_t steps = 0;
};

/// Run the frontend over frames of a simulation, the gyro rotation taken from the truth (optionally
/// perturbed), and score it as `sulvio track` does.
Score run(const sim::Simulation& s, std::size_t frames, bool gyro, const FrontendOptions& fo = {}) {
  StereoFrontend fe(s.camera(0), s.camera(1), fo);
  std::map<std::uint64_t, Vec3> X;
  std::map<std::uint64_t, std::pair<Vec2, Vec2>> last;
  std::vector<double> track_err, stereo_err;
  std::size_t steps = 0, bad = 0;
  double stereo = 0, ms = 0;
  for (std::size_t f = 0; f < frames; ++f) {
    const int64_t t = s.frame_times()[f];
    std::optional<Mat3> R;
    if (gyro && f > 0) R = (s.T_w_c(0, s.frame_times()[f - 1]).so3().inverse() * s.T_w_c(0, t).so3()).matrix();
    const FrameRecord rec = fe.process(t, s.render(0, f), s.render(1, f), R);
    stereo += static_cast<double>(rec.stereo_matches);
    ms += rec.timings.total_ms;
    std::map<std::uint64_t, std::pair<Vec2, Vec2>> next;
    for (const FeatureObservation& o : rec.features) {
      CHECK(std::isfinite(o.quality[QualitySignal::kDetectorScore]));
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
      if (o.stereo)
        if (const auto p = s.feature_point(0, t, o.px0))
          if (const auto uv1 = s.project(1, t, *p)) stereo_err.push_back((*uv1 - o.px1).norm());
      // Normalized coordinates are the undistorted pixels.
      Vec3 b;
      REQUIRE(s.camera(0).model->unproject(o.px0, &b));
      CHECK((b.hnormalized() - o.xy0).norm() < 1e-6);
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
  CHECK(with_gyro.steps > 3000);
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
  CHECK(no_refinement.track_median > with_gyro.track_median);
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
  while (stream.next(&im)) recs.push_back(fe.process(im.t_ns, im.cam0, im.cam1));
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
  // Every stereo match is in front of both cameras with a small epipolar error.
  for (const auto& o : recs[1].features)
    if (o.stereo) CHECK(o.quality[QualitySignal::kStereoEpipolarError] <= fe.options().stereo_max_epipolar_px);
  const fs::path dbg = fs::path(SULVIO_TEST_TMP) / "frontend_debug.png";
  fs::create_directories(dbg.parent_path());
  fe.write_debug_image(dbg);
  CHECK(fs::file_size(dbg) > 10000);
  CHECK(load_gray_image(dbg).width == 2 * 752);
}

TEST_CASE("Frontend goes on across a corrupt image; bad options are rejected", "[frontend][io]") {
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
