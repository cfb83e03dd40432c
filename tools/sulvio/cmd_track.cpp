// sulvio track: the stereo frontend alone over an EuRoC folder. Per-frame and summary statistics,
// the track-length histogram, ms per stereo frame with the stage breakdown, and on a simulated
// folder (mav0/sim/) the errors against the simulator's truth.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <numeric>

#include "common/json_io.hpp"
#include "common/stereo_brightness.hpp"
#include "sim/simulation.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/geometry.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/metrics.hpp"
#include "sulvio/factors/imu_preintegration.hpp"
#include "sulvio/frontend/image_stream.hpp"
#include "sulvio/frontend/stereo_frontend.hpp"

namespace sulvio::tools {
namespace {

double median(std::vector<double> v) { return v.empty() ? std::nan("") : compute_stats(std::move(v)).median; }
double mean(const std::vector<double>& v) { return v.empty() ? std::nan("") : std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size()); }
double percentile(std::vector<double> v, double q) {
  if (v.empty()) return std::nan("");
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(q * static_cast<double>(v.size() - 1))];
}

/// Rotation of the body from t0 to t1 by the gyro, bias removed: the preintegrated rotation; none
/// where the IMU does not reach both ends (the stream's ends; a gap inside is bridged linearly).
std::optional<Mat3> gyro_rotation(const EurocDataset& ds, int64_t t0, int64_t t1, const Vec3& bias) {
  const std::vector<ImuSample> imu = ds.imu_between(t0, t1);
  if (t1 <= t0 || imu.empty() || imu.front().t_ns > t0 || imu.back().t_ns < t1) return std::nullopt;
  return ImuPreintegration::integrate_window(imu, t0, t1, bias, Vec3::Zero(), ImuNoise{}).delta_R().matrix();
}

/// Photometric statistics of one image, accumulated over a sequence: what the realism comparison
/// between simulated and real sequences reads (docs/simulator.md).
struct ImageStats {
  double frames = 0, mean = 0, stdev = 0, saturated = 0, grad_below[3] = {0, 0, 0};
  static constexpr double kGradEdges[3] = {1.0, 4.0, 16.0};  // DN/px
  // Frame-to-frame brightness: the log ratio of the sums over the pixels in mid-tones (50-200 DN,
  // away from black and saturation) in both images. A change of 0.6% or more counts as an exposure
  // step (the real V1_01 frames: steps of 1.4-1.9%, the rest within +-0.4%).
  static constexpr double kStepLog = 0.006;
  // The drift: the brightness summed over the changes below a step, its RMS change over 40 frames.
  // An auto-exposure that over-corrects undoes a step at its next update (3 frames later on EuRoC).
  static constexpr std::size_t kDriftFrames = 40, kUpdateFrames = 3;
  GrayImage prev;
  std::size_t pairs = 0, steps = 0;
  std::vector<double> small;  // the changes below a step
  std::vector<double> level{0.0};  // the brightness without the steps, log, one per frame
  std::vector<std::pair<std::size_t, int>> step_at;  // pair index, sign
  void add_change(const GrayImage& im) {
    if (prev.width == im.width && prev.height == im.height && !im.pixels.empty()) {
      double a = 0, b = 0;
      for (std::size_t i = 0; i < im.pixels.size(); ++i) {
        const int p = prev.pixels[i], c = im.pixels[i];
        if (p >= 50 && p <= 200 && c >= 50 && c <= 200) a += p, b += c;
      }
      if (a > 0 && b > 0) {
        const double d = std::log(b / a);
        if (std::abs(d) >= kStepLog) {
          ++steps;
          step_at.emplace_back(pairs, d > 0 ? 1 : -1);
          level.push_back(level.back());
        } else {
          small.push_back(d);
          level.push_back(level.back() + d);
        }
        ++pairs;
      }
    }
    prev = im;
  }
  void add(const GrayImage& im) {
    add_change(im);
    const int w = im.width, h = im.height;
    if (w < 3 || h < 3) return;
    double sum = 0, sum2 = 0;
    std::size_t sat = 0, below[3] = {0, 0, 0}, inner = 0;
    for (int y = 0; y < h; ++y) {
      const std::uint8_t* r = &im.pixels[static_cast<std::size_t>(y) * static_cast<std::size_t>(w)];
      for (int x = 0; x < w; ++x) {
        sum += r[x];
        sum2 += static_cast<double>(r[x]) * r[x];
        sat += r[x] >= 250;
      }
      if (y == 0 || y == h - 1) continue;
      const std::uint8_t* up = r - w;
      const std::uint8_t* down = r + w;
      for (int x = 1; x < w - 1; ++x) {
        // Central differences, |g|^2 compared with the squared edges (no square root).
        const double gx = 0.5 * (r[x + 1] - r[x - 1]), gy = 0.5 * (down[x] - up[x]), g2 = gx * gx + gy * gy;
        for (int k = 0; k < 3; ++k) below[k] += g2 < kGradEdges[k] * kGradEdges[k];
        ++inner;
      }
    }
    const double n = static_cast<double>(w) * h, m = sum / n;
    frames += 1;
    mean += m;
    stdev += std::sqrt(std::max(0.0, sum2 / n - m * m));
    saturated += static_cast<double>(sat) / n;
    for (int k = 0; k < 3; ++k) grad_below[k] += static_cast<double>(below[k]) / static_cast<double>(inner);
  }
  double drift_rms() const {
    if (level.size() <= kDriftFrames) return std::nan("");
    double sum = 0;
    for (std::size_t k = kDriftFrames; k < level.size(); ++k) sum += (level[k] - level[k - kDriftFrames]) * (level[k] - level[k - kDriftFrames]);
    return std::sqrt(sum / static_cast<double>(level.size() - kDriftFrames));
  }
  std::size_t steps_undone() const {
    std::size_t n = 0;
    for (const auto& [i, sign] : step_at)
      n += std::any_of(step_at.begin(), step_at.end(), [&](const auto& o) {
        return o.second == -sign && (o.first == i + kUpdateFrames || o.first + kUpdateFrames == i);
      });
    return n;
  }
  nlohmann::ordered_json json() const {
    const double f = std::max(frames, 1.0);
    return {{"mean_dn", mean / f},
            {"std_dn", stdev / f},
            {"saturated_share", saturated / f},
            {"gradient_below_1", grad_below[0] / f},
            {"gradient_below_4", grad_below[1] / f},
            {"gradient_below_16", grad_below[2] / f},
            {"exposure_steps_per_100_frames", pairs ? 100.0 * static_cast<double>(steps) / static_cast<double>(pairs) : std::nan("")},
            {"brightness_change_std_pct", small.size() > 1 ? 100.0 * compute_stats(small).std : std::nan("")},
            {"exposure_steps_undone_per_100_frames", pairs ? 100.0 * static_cast<double>(steps_undone()) / static_cast<double>(pairs) : std::nan("")},
            {"brightness_drift_40_frames_rms_pct", 100.0 * drift_rms()}};
  }
};

}  // namespace

Action register_track(CLI::App& app) {
  struct Opts {
    std::string dataset, debug_dir, json, failures_csv, gyro = "auto", ransac = "auto", equalize = "none";
    std::size_t frames = 0, start = 0;
    int features = 200, threads = 1, klt_window = FrontendOptions{}.klt_window, levels = FrontendOptions{}.pyramid_levels;
    double fb = 0.5, ransac_px = 1.0, min_score = FrontendOptions{}.min_detector_score, stereo_guess_px = FrontendOptions{}.stereo_guess_radius_px;
    bool per_frame = true, temporal_gain = true;
    int stereo_highpass = FrontendOptions{}.stereo_highpass_px;
    double min_corner_ratio = FrontendOptions{}.min_corner_ratio;
    double outlier_px = 2.0;
  };
  auto o = std::make_shared<Opts>();
  app.add_option("dataset", o->dataset, "EuRoC folder (the one holding mav0/, or mav0 itself)")->required();
  app.add_option("--frames", o->frames, "Process at most N stereo frames (0: all)");
  app.add_option("--start", o->start, "Skip the first N stereo frames");
  app.add_option("--debug-images", o->debug_dir, "Write an image of features, tracks and stereo matches per frame into DIR");
  app.add_option("--json", o->json, "Write the summary as JSON");
  app.add_option("--stereo-failures", o->failures_csv,
                 "Write every refused stereo match as CSV: frame time, feature id, new or tracked, check, cam0 pixel, where cam1's KLT "
                 "ended, epipolar distance (px)");
  app.add_option("--features", o->features, "Target number of features")->check(CLI::PositiveNumber);
  app.add_option("--klt-window", o->klt_window, "KLT window side (odd, px)");
  app.add_option("--pyramid-levels", o->levels, "KLT pyramid levels above the base");
  app.add_option("--max-fb-px", o->fb, "Forward-backward check threshold, px");
  app.add_option("--ransac-px", o->ransac_px, "RANSAC threshold, px");
  app.add_option("--min-score", o->min_score, "Weakest corner accepted (Shi-Tomasi min eigenvalue, mean over 7x7, DN^2/px^2)");
  app.add_option("--min-corner-ratio", o->min_corner_ratio,
                 "Drop a corner whose smaller eigenvalue is below this fraction of the larger one (a straight edge; 0: off)")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 0.999));
  app.add_option("--stereo-guess-px", o->stereo_guess_px,
                 "A tracked feature without a stereo match seeds cam1's KLT with its stereo-matched neighbours' median disparity "
                 "within this radius (0: from the default depth of 3 m)")
      ->check(CLI::NonNegativeNumber);
  app.add_flag("!--no-temporal-gain", o->temporal_gain, "Do not compensate exposure changes between frames before the temporal KLT");
  app.add_option("--stereo-highpass-px", o->stereo_highpass,
                 "Match the stereo pair on pyramid levels minus their mean over a box of this side (odd px; 0: the images as they are)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  app.add_option("--threads", o->threads, "OpenCV threads (the frontend's figures are single-threaded)")->check(CLI::PositiveNumber);
  app.add_option("--gyro", o->gyro,
                 "Gyro prediction and 2-point RANSAC: auto (bias from the ground truth when present, else 0), zero-bias, off")
      ->check(CLI::IsMember({"auto", "zero-bias", "off"}));
  app.add_option("--ransac", o->ransac, "auto (2-point with gyro, else 5-point), 2pt, 5pt, none")->check(CLI::IsMember({"auto", "2pt", "5pt", "none"}));
  app.add_option("--equalize", o->equalize, "Preprocessing: none, hist, clahe")->check(CLI::IsMember({"none", "hist", "clahe"}));
  app.add_option("--outlier-px", o->outlier_px, "On simulated data: a tracked or stereo point farther than this from the truth is an outlier");
  app.add_flag("!--no-per-frame", o->per_frame, "Print the summary only");
  return [o] {
    EurocOptions eo;
    eo.allow_missing_images = true;
    const EurocDataset ds = EurocDataset::open(o->dataset, eo);
    for (const auto& w : ds.warnings()) spdlog::warn("{}", w.str());
    if (ds.stereo_frames().empty()) throw IoError(o->dataset, "no stereo frames");
    set_frontend_threads(o->threads);

    FrontendOptions fo;
    fo.target_features = o->features;
    fo.klt_window = o->klt_window;
    fo.pyramid_levels = o->levels;
    fo.max_fb_error_px = o->fb;
    fo.ransac_threshold_px = o->ransac_px;
    fo.min_detector_score = o->min_score;
    fo.min_corner_ratio = o->min_corner_ratio;
    fo.stereo_guess_radius_px = o->stereo_guess_px;
    fo.temporal_gain_compensation = o->temporal_gain;
    fo.stereo_highpass_px = o->stereo_highpass;
    fo.ransac = o->ransac == "2pt" ? RansacModel::kTwoPointGyro : o->ransac == "5pt" ? RansacModel::kEssential5pt
              : o->ransac == "none" ? RansacModel::kNone : RansacModel::kAuto;
    fo.equalization = o->equalize == "hist" ? FrontendOptions::Equalization::kHistogram
                    : o->equalize == "clahe" ? FrontendOptions::Equalization::kClahe : FrontendOptions::Equalization::kNone;

    // Truth, when the folder was written by `sulvio simulate`.
    std::optional<sim::Simulation> truth;
    if (std::filesystem::exists(ds.mav0() / "sim" / "scene.yaml")) {
      truth = sim::Simulation::load(ds.mav0());
      spdlog::info("simulated folder: scoring against the truth (preset {}, seed {})", truth->preset().name, truth->seed());
    }
    const bool use_gyro = o->gyro != "off" && !ds.imu().empty();
    const bool gt_bias = o->gyro == "auto" && ds.has_groundtruth();
    if (use_gyro) spdlog::info("gyro prediction on, bias {}", gt_bias ? "from the ground truth" : "zero");
    // An uncorrected gyro bias (EuRoC: up to 0.08 rad/s, 2 px per frame) would make 2-point RANSAC
    // reject good tracks: without a known bias the rotation only predicts, and RANSAC is 5-point.
    if (use_gyro && !gt_bias && fo.ransac == RansacModel::kAuto) fo.ransac = RansacModel::kEssential5pt;
    StereoFrontend frontend(ds.cam0(), ds.cam1(), fo);
    if (!o->debug_dir.empty()) std::filesystem::create_directories(o->debug_dir);
    std::unique_ptr<std::FILE, int (*)(std::FILE*)> failures_out(nullptr, &std::fclose);
    if (!o->failures_csv.empty()) {
      failures_out.reset(std::fopen(o->failures_csv.c_str(), "w"));
      if (!failures_out) throw IoError(o->failures_csv, "cannot be written");
      std::fprintf(failures_out.get(), "t_ns,id,new,check,x0,y0,x1,y1,epipolar_px\n");
    }

    StereoImageStream stream(ds);
    stream.seek(std::min(o->start, stream.size()));
    const std::size_t end = o->frames ? std::min(stream.size(), stream.position() + o->frames) : stream.size();
    const Mat3 R_b_c0 = ds.cam0().T_b_c.so3().matrix();
    // A stereo match's depth along cam0's axis, triangulated through the folder's own sensor.yaml from
    // the frontend's undistorted coordinates.
    const std::vector<SE3> rig = {SE3(), ds.cam0().T_b_c.inverse() * ds.cam1().T_b_c};
    auto stereo_depth = [&](const FeatureObservation& f) {
      Vec3 p;
      if (!triangulate(rig, {f.xy0.homogeneous().normalized(), f.xy1.homogeneous().normalized()}, &p)) return std::nan("");
      return p.z();
    };

    std::vector<double> ms, stereo_counts, feature_counts, track_err, disp_err;
    FrontendTimings sum;
    std::size_t st_lost = 0, st_lr = 0, st_epi = 0, st_depth = 0;
    std::size_t lost_klt = 0, lost_refinement = 0, lost_ransac = 0, gain_compensated = 0;
    ImageStats image_stats[2];
    tools::StereoBrightnessRatio brightness_ratio;
    // Quality signals: the detector score at detection, the KLT residual of tracked observations,
    // the epipolar error of stereo matches and the gradient strength of all.
    std::vector<double> q_score, q_residual, q_epipolar, q_gradient, disparity, depth;
    std::size_t tracked_obs = 0, outliers = 0, stereo_obs = 0, stereo_outliers = 0, failures = 0;
    // Errors against the truth by track age: 1, 2-3, 4-7, ... frames.
    constexpr int kAgeBins = 7;
    std::vector<std::vector<double>> err_by_age(kAgeBins);
    std::vector<std::size_t> hidden_by_age(kAgeBins, 0);
    auto age_bin = [](int age) { int b = 0; while (b + 1 < kAgeBins && age >= (2 << b)) ++b; return b; };
    std::map<std::uint64_t, int> alive_length;  // id -> observations so far
    std::map<std::uint64_t, Vec3> first_point;  // id -> true 3D point at detection
    // Frame-to-frame correspondence check (what RANSAC acts on): last tracked pixel and last true
    // projection per id; a step is wrong if the point is hidden or the two displacements differ
    // by more than 1 px.
    std::map<std::uint64_t, std::pair<Vec2, Vec2>> last_step;
    std::size_t steps = 0, bad_steps = 0;
    std::vector<double> step_err;
    std::vector<int> lengths;
    std::optional<int64_t> prev_t;
    std::size_t processed = 0;
    if (o->per_frame)
      std::printf("%6s %20s %5s %5s %5s %5s %4s %4s %7s\n", "frame", "t_ns", "feat", "track", "new", "stereo", "fb", "rsc", "ms");
    while (stream.position() < end) {
      StereoImages images;
      try {
        if (!stream.next(&images)) break;
      } catch (const IoError& e) {
        spdlog::error("{} (skipped; tracking goes on with the next frame)", e.what());
        ++failures;
        continue;
      }
      std::optional<Mat3> R;
      if (use_gyro && prev_t) {
        Vec3 bias = Vec3::Zero();
        if (gt_bias) {
          const auto& gt = ds.groundtruth();
          const auto it = std::lower_bound(gt.begin(), gt.end(), images.t_ns, [](const GroundTruthState& g, int64_t t) { return g.t_ns < t; });
          bias = (it == gt.end() ? gt.back() : *it).b_g;
        }
        if (const auto R_b = gyro_rotation(ds, *prev_t, images.t_ns, bias)) R = R_b_c0.transpose() * *R_b * R_b_c0;
      }
      const FrameRecord rec = frontend.process(images.t_ns, images.cam0, images.cam1, R);
      prev_t = images.t_ns;
      ++processed;
      st_lost += rec.stereo_lost, st_lr += rec.stereo_lr, st_epi += rec.stereo_epipolar, st_depth += rec.stereo_depth;
      if (failures_out) {
        static constexpr const char* kCheckName[] = {"klt_lost", "right_to_left", "epipolar", "depth"};
        for (const StereoFailure& sf : rec.stereo_failures)
          std::fprintf(failures_out.get(), "%lld,%llu,%d,%s,%.3f,%.3f,%.3f,%.3f,%.4f\n", static_cast<long long>(rec.t_ns),
                       static_cast<unsigned long long>(sf.id), sf.is_new ? 1 : 0, kCheckName[static_cast<int>(sf.check)], sf.px0.x(),
                       sf.px0.y(), sf.px1.x(), sf.px1.y(), sf.epipolar_px);
      }
      lost_klt += rec.rejected_fb, lost_refinement += rec.rejected_refinement, lost_ransac += rec.rejected_ransac;
      gain_compensated += rec.temporal_gain != 1.0;
      image_stats[0].add(images.cam0);
      image_stats[1].add(images.cam1);
      for (const auto& f : rec.features) {
        const QualitySignals& q = f.quality;
        auto keep = [](std::vector<double>& v, double x) { if (std::isfinite(x)) v.push_back(x); };
        if (f.age == 0) keep(q_score, q[QualitySignal::kDetectorScore]);
        else keep(q_residual, q[QualitySignal::kKltResidual]);
        if (f.stereo) {
          keep(q_epipolar, q[QualitySignal::kStereoEpipolarError]), keep(disparity, f.px0.x() - f.px1.x()), keep(depth, stereo_depth(f));
          brightness_ratio.add(images.cam0, images.cam1, f.px0, f.px1);
        }
        keep(q_gradient, q[QualitySignal::kGradientStrength]);
      }
      ms.push_back(rec.timings.total_ms);
      stereo_counts.push_back(static_cast<double>(rec.stereo_matches));
      feature_counts.push_back(static_cast<double>(rec.features.size()));
      sum.pyramid_ms += rec.timings.pyramid_ms, sum.temporal_ms += rec.timings.temporal_ms, sum.ransac_ms += rec.timings.ransac_ms;
      sum.detect_ms += rec.timings.detect_ms, sum.stereo_ms += rec.timings.stereo_ms, sum.signals_ms += rec.timings.signals_ms;
      // Track lengths: a track that is not in this frame has ended.
      std::map<std::uint64_t, int> now;
      for (const auto& f : rec.features) now[f.id] = (alive_length.count(f.id) ? alive_length[f.id] : 0) + 1;
      for (const auto& [id, len] : alive_length)
        if (!now.count(id)) lengths.push_back(len), first_point.erase(id), last_step.erase(id);
      alive_length.swap(now);
      if (truth) {
        for (const auto& f : rec.features) {
          if (f.age == 0) {
            if (const auto X = truth->feature_point(0, rec.t_ns, f.px0)) {
              first_point[f.id] = *X;
              last_step[f.id] = {f.px0, truth->project(0, rec.t_ns, *X, false).value_or(f.px0)};
            }
          } else if (first_point.count(f.id)) {
            ++tracked_obs;
            const auto uv = truth->project(0, rec.t_ns, first_point[f.id]);
            if (last_step.count(f.id)) {
              ++steps;
              const auto& [px_prev, true_prev] = last_step[f.id];
              if (uv) step_err.push_back(((f.px0 - px_prev) - (*uv - true_prev)).norm());
              if (!uv || ((f.px0 - px_prev) - (*uv - true_prev)).norm() > 1.0) ++bad_steps;
              if (uv) last_step[f.id] = {f.px0, *uv};
              else last_step.erase(f.id);
            }
            if (!uv) {
              ++outliers;
              ++hidden_by_age[static_cast<std::size_t>(age_bin(f.age))];
            } else {
              const double e = (*uv - f.px0).norm();
              track_err.push_back(e);
              err_by_age[static_cast<std::size_t>(age_bin(f.age))].push_back(e);
              outliers += e > o->outlier_px;
            }
          }
          if (f.stereo) {
            ++stereo_obs;
            const auto X = truth->feature_point(0, rec.t_ns, f.px0);
            const auto uv1 = X ? truth->project(1, rec.t_ns, *X) : std::nullopt;
            if (!uv1) {
              ++stereo_outliers;
            } else {
              const double e = (*uv1 - f.px1).norm();
              disp_err.push_back(e);
              stereo_outliers += e > o->outlier_px;
            }
          }
        }
      }
      if (o->per_frame)
        std::printf("%6zu %20lld %5zu %5zu %5zu %5zu %4zu %4zu %7.2f\n", images.index, static_cast<long long>(rec.t_ns), rec.features.size(),
                    rec.tracked, rec.detected, rec.stereo_matches, rec.rejected_fb, rec.rejected_ransac, rec.timings.total_ms);
      if (!o->debug_dir.empty()) frontend.write_debug_image(std::filesystem::path(o->debug_dir) / (std::to_string(rec.t_ns) + ".png"));
    }
    if (failures_out) {
      const bool bad = std::ferror(failures_out.get()) != 0;
      if (std::fclose(failures_out.release()) != 0 || bad) throw IoError(o->failures_csv, "write failed");
    }
    if (processed == 0) throw IoError(o->dataset, "no frame could be processed");
    for (const auto& [id, len] : alive_length) lengths.push_back(len);

    // Summary.
    const double n = static_cast<double>(processed);
    std::printf("\n%zu stereo frames (%zu unreadable), %.1f features and %.1f stereo matches per frame on average\n", processed, failures,
                mean(feature_counts), mean(stereo_counts));
    std::printf("stereo failures per frame: KLT lost %.1f, right-to-left check %.1f, epipolar %.1f, depth %.1f\n", st_lost / n, st_lr / n,
                st_epi / n, st_depth / n);
    std::printf("temporal losses per frame: KLT or forward-backward %.1f, reference alignment %.1f, RANSAC %.1f\n", lost_klt / n,
                lost_refinement / n, lost_ransac / n);
    std::printf("exposure changes compensated before the temporal KLT: %zu frames\n", gain_compensated);
    for (int c = 0; c < 2; ++c) {
      const auto j = image_stats[c].json();
      std::printf("cam%d images: mean %.1f DN, std %.1f DN, saturated %.2f%%, gradient below 1 / 4 / 16 DN/px: %.3f / %.3f / %.3f\n", c,
                  j["mean_dn"].get<double>(), j["std_dn"].get<double>(), 100.0 * j["saturated_share"].get<double>(), j["gradient_below_1"].get<double>(),
                  j["gradient_below_4"].get<double>(), j["gradient_below_16"].get<double>());
    }
    std::printf("quality signals, median / 90%%: detector score %.1f / %.1f, KLT residual %.2f / %.2f DN, epipolar %.3f / %.3f px, gradient %.1f / %.1f DN/px\n",
                median(q_score), percentile(q_score, 0.9), median(q_residual), percentile(q_residual, 0.9), median(q_epipolar),
                percentile(q_epipolar, 0.9), median(q_gradient), percentile(q_gradient, 0.9));
    std::printf("stereo disparity (raw x0 - x1), 10%% / median / 90%%: %.1f / %.1f / %.1f px\n", percentile(disparity, 0.1), median(disparity), percentile(disparity, 0.9));
    std::printf("stereo depth along cam0's axis, 10%% / median / 90%%: %.2f / %.2f / %.2f m\n", percentile(depth, 0.1), median(depth), percentile(depth, 0.9));
    std::printf("ms per stereo frame: median %.2f, mean %.2f, 95%% %.2f (%d OpenCV thread%s)\n", median(ms), mean(ms), percentile(ms, 0.95),
                o->threads, o->threads == 1 ? "" : "s");
    std::printf("  pyramids %.2f | temporal KLT %.2f | RANSAC %.2f | detection %.2f | stereo %.2f | records %.2f (mean ms)\n",
                sum.pyramid_ms / n, sum.temporal_ms / n, sum.ransac_ms / n, sum.detect_ms / n, sum.stereo_ms / n, sum.signals_ms / n);
    const int edges[] = {1, 2, 4, 8, 16, 32, 64, 1 << 30};
    std::printf("track lengths (frames observed, %zu tracks):\n", lengths.size());
    std::vector<std::size_t> hist(7, 0);
    for (int len : lengths)
      for (std::size_t b = 0; b < 7; ++b)
        if (len >= edges[b] && len < edges[b + 1]) ++hist[b];
    for (std::size_t b = 0; b < 7; ++b)
      std::printf("  %3d-%-3s %6zu\n", edges[b], b == 6 ? "" : std::to_string(edges[b + 1] - 1).c_str(), hist[b]);
    const double outlier_fraction = tracked_obs ? static_cast<double>(outliers) / static_cast<double>(tracked_obs) : std::nan("");
    if (truth) {
      std::printf("against the truth: temporal error median %.3f px (95%% %.3f) over %zu tracked observations, outliers (> %.1f px or hidden) %.3f%%\n",
                  median(track_err), percentile(track_err, 0.95), tracked_obs, o->outlier_px, 100.0 * outlier_fraction);
      std::printf("  frame-to-frame displacement error median %.3f px (95%% %.3f); wrong correspondences (hidden, or off by > 1 px) %.3f%% of %zu\n",
                  median(step_err), percentile(step_err, 0.95), steps ? 100.0 * static_cast<double>(bad_steps) / static_cast<double>(steps) : 0.0, steps);
      std::printf("  by track age (frames): %8s %8s %10s %9s %9s\n", "age", "count", "median px", "> outlier", "hidden");
      for (int b = 0; b < kAgeBins; ++b) {
        const auto& e = err_by_age[static_cast<std::size_t>(b)];
        const std::size_t far = static_cast<std::size_t>(std::count_if(e.begin(), e.end(), [&](double x) { return x > o->outlier_px; }));
        const std::size_t cnt = e.size() + hidden_by_age[static_cast<std::size_t>(b)];
        std::printf("  %22s %4d-%-3s %8zu %10.3f %8.2f%% %8.2f%%\n", "", 1 << b, b + 1 == kAgeBins ? "" : std::to_string((2 << b) - 1).c_str(), cnt,
                    median(e), cnt ? 100.0 * static_cast<double>(far) / static_cast<double>(cnt) : 0.0,
                    cnt ? 100.0 * static_cast<double>(hidden_by_age[static_cast<std::size_t>(b)]) / static_cast<double>(cnt) : 0.0);
      }
      std::printf("                   stereo (disparity) error median %.3f px (95%% %.3f) over %zu matches, outliers %.3f%%\n", median(disp_err),
                  percentile(disp_err, 0.95), stereo_obs, stereo_obs ? 100.0 * static_cast<double>(stereo_outliers) / static_cast<double>(stereo_obs) : 0.0);
    }
    if (!o->json.empty()) {
      nlohmann::ordered_json j;
      j["frames"] = processed;
      j["unreadable_frames"] = failures;
      j["mean_features"] = mean(feature_counts);
      j["mean_stereo_matches"] = mean(stereo_counts);
      j["ms_per_frame_median"] = median(ms);
      j["ms_per_frame_mean"] = mean(ms);
      j["ms_pyramid"] = sum.pyramid_ms / n;
      j["ms_temporal"] = sum.temporal_ms / n;
      j["ms_ransac"] = sum.ransac_ms / n;
      j["ms_detect"] = sum.detect_ms / n;
      j["ms_stereo"] = sum.stereo_ms / n;
      j["ms_records"] = sum.signals_ms / n;
      j["track_length_histogram"] = hist;
      j["stereo_failures_per_frame"] = {{"klt_lost", st_lost / n}, {"right_to_left", st_lr / n}, {"epipolar", st_epi / n}, {"depth", st_depth / n}};
      j["temporal_losses_per_frame"] = {{"klt", lost_klt / n}, {"refinement", lost_refinement / n}, {"ransac", lost_ransac / n}};
      j["temporal_gain_compensated_frames"] = gain_compensated;
      j["images"] = {{"cam0", image_stats[0].json()}, {"cam1", image_stats[1].json()}};
      double bx = std::nan(""), by = std::nan("");
      brightness_ratio.fit(&bx, &by);
      j["stereo_brightness_ratio"] = {{"x_slope_per_width", bx}, {"y_slope_per_width", by}, {"count", brightness_ratio.count}};
      auto dist = [&](const std::vector<double>& v) { return nlohmann::ordered_json{{"median", median(v)}, {"p90", percentile(v, 0.9)}, {"count", v.size()}}; };
      j["quality_signals"] = {{"detector_score", dist(q_score)}, {"klt_residual_dn", dist(q_residual)}, {"epipolar_px", dist(q_epipolar)},
                              {"gradient_dn_px", dist(q_gradient)}};
      // Raw: cam0's x minus cam1's, distorted pixels (EuRoC's cameras are not rectified: it holds the
      // principal points' difference and the distortion). For comparing scenes seen by one rig.
      j["stereo_disparity_px"] = dist(disparity);
      j["stereo_disparity_px"]["p10"] = percentile(disparity, 0.1);
      j["stereo_depth_m"] = dist(depth);
      j["stereo_depth_m"]["p10"] = percentile(depth, 0.1);
      if (truth) {
        j["median_track_error_px"] = median(track_err);
        j["outlier_fraction"] = outlier_fraction;
        j["median_disparity_error_px"] = median(disp_err);
        j["median_step_error_px"] = median(step_err);
        j["step_outlier_fraction"] = steps ? static_cast<double>(bad_steps) / static_cast<double>(steps) : 0.0;
        j["stereo_outlier_fraction"] = stereo_obs ? static_cast<double>(stereo_outliers) / static_cast<double>(stereo_obs) : 0.0;
      }
      write_json_file(o->json, j);
    }
    return 0;
  };
}

}  // namespace sulvio::tools
