// sulvio imu-check: is the IMU factor consistent with an IMU stream and a ground truth with
// velocities and biases? Whitened residuals at the reference states for several interval lengths,
// first with sensor.yaml's white noise alone, then with the error model of
// factors/imu_consistency.hpp fitted by maximum likelihood, checked on held-out intervals.
#include <spdlog/spdlog.h>

#include <cstdio>
#include <filesystem>
#include <memory>

#include "common/json.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/camera.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/factors/imu_consistency.hpp"

namespace sulvio::tools {
namespace {

namespace fs = std::filesystem;

struct ImuCheckArgs {
  std::string imu, gt, imu_yaml, fit = "all", json;
  std::vector<double> intervals = {0.05, 0.1, 0.25, 0.5, 1.0};
  double gravity = 9.81;
  ImuErrorModel start;
};

constexpr unsigned kRefTerms = (1u << 0) | (1u << 1);
constexpr unsigned kImuTerms = (1u << 2) | (1u << 3) | (1u << 5);  // the gyro walk is not identifiable over ~1 s

void summary_json(JsonWriter& j, const char* key, const ImuChi2Summary& s) {
  j.begin_object(key).value("count", s.count).value("mean", s.mean).value("median", s.median).value("p95", s.p95);
  j.begin_array("block_mean_R_v_p");
  for (int k = 0; k < 3; ++k) j.value(nullptr, s.block_mean[k]);
  j.end_array().end_object();
}

void model_json(JsonWriter& j, const char* key, const ImuErrorModel& m) {
  j.begin_object(key);
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) j.value(ImuErrorModel::term_name(k), m.term(k));
  j.end_object();
}

int run_imu_check(ImuCheckArgs a) {
  if (a.imu_yaml.empty()) {
    a.imu_yaml = (fs::path(a.imu).parent_path() / "sensor.yaml").string();
    if (!fs::exists(a.imu_yaml)) throw IoError(a.imu_yaml, "no sensor.yaml beside the IMU csv; give its noise densities with --imu-yaml");
  }
  const ImuCalibration calib = load_euroc_imu(a.imu_yaml);
  const ImuNoise noise = ImuNoise::from(calib);
  const std::vector<ImuSample> imu = read_euroc_imu(a.imu);
  const std::vector<GroundTruthState> gt = read_euroc_groundtruth(a.gt);
  const Vec3 g(0.0, 0.0, -a.gravity);
  spdlog::info("{} IMU samples from {}, {} reference states from {}", imu.size(), a.imu, gt.size(), a.gt);

  std::vector<std::vector<ImuCheckInterval>> by_length;
  std::vector<ImuCheckInterval> all;
  for (const double len : a.intervals) {
    std::size_t gaps = 0;
    by_length.push_back(make_imu_check_intervals(imu, gt, len, noise, g, &gaps));
    if (gaps) spdlog::warn("{} intervals of {} s skipped: a gap of more than 4 periods in {}", gaps, len, a.imu);
    all.insert(all.end(), by_length.back().begin(), by_length.back().end());
    if (by_length.back().empty()) spdlog::warn("no interval of {} s where the IMU covers the reference states", len);
  }
  if (all.empty()) throw IoError(a.gt, "the reference states and the IMU stream share no interval");
  const int64_t t0 = all.front().t0_ns;

  ImuErrorModel walk;  // sensor.yaml's white noise and bias walk only
  walk.gyro_walk = noise.gyro_random_walk;
  walk.accel_walk = noise.accel_random_walk;
  ImuErrorModel start = a.start;
  if (!(start.gyro_walk > 0.0)) start.gyro_walk = noise.gyro_random_walk;
  if (!(start.accel_walk > 0.0)) start.accel_walk = noise.accel_random_walk;
  const unsigned free_terms = a.fit == "all" ? (kRefTerms | kImuTerms) : a.fit == "reference" ? kRefTerms : 0u;
  const ImuErrorModel model = free_terms ? fit_imu_error_model(all, start, free_terms) : start;
  // Two-fold check of the fit: intervals starting in even / odd 2 s blocks.
  ImuErrorModel folds[2] = {model, model};
  if (free_terms)
    for (int p = 0; p < 2; ++p) {
      std::vector<ImuCheckInterval> train;
      for (const auto& v : by_length) {
        const auto part = imu_check_fold(v, t0, p);
        train.insert(train.end(), part.begin(), part.end());
      }
      folds[p] = fit_imu_error_model(train, start, free_terms);
    }

  std::printf("sulvio imu-check\n  imu  %s (%zu samples)\n  gt   %s (%zu states)\n  yaml %s\n", a.imu.c_str(), imu.size(), a.gt.c_str(), gt.size(),
              a.imu_yaml.c_str());
  std::printf("  white noise: gyro %.4g rad/s/sqrt(Hz), accel %.4g m/s^2/sqrt(Hz); walk: gyro %.4g, accel %.4g\n", noise.gyro_noise_density,
              noise.accel_noise_density, noise.gyro_random_walk, noise.accel_random_walk);
  std::printf("  error model (%s):", a.fit == "all" ? "fitted on all intervals" : a.fit == "reference" ? "reference terms fitted, IMU terms given" : "given");
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) std::printf(" %s %.3g", ImuErrorModel::term_name(k), model.term(k));
  std::printf("\n  accel walk %.1fx sensor.yaml\n\n", noise.accel_random_walk > 0 ? model.accel_walk / noise.accel_random_walk : 0.0);
  std::printf("  chi2 of the whitened residual, 9 dof (chi2(9): mean 9, median 8.34, p95 16.9)\n");
  std::printf("  %8s %6s | %10s %8s | %8s | %8s %8s %8s | %9s\n", "interval", "n", "yaml mean", "median", "+walk", "model", "median", "p95",
              free_terms ? "held out" : "");
  std::vector<ImuChi2Summary> white(by_length.size()), walked(by_length.size()), fitted(by_length.size());
  std::vector<double> held(by_length.size(), 0.0);
  for (std::size_t k = 0; k < by_length.size(); ++k) {
    white[k] = summarize_imu_chi2(by_length[k], ImuErrorModel{});
    walked[k] = summarize_imu_chi2(by_length[k], walk);
    fitted[k] = summarize_imu_chi2(by_length[k], model);
    if (free_terms)
      for (int p = 0; p < 2; ++p) held[k] += 0.5 * summarize_imu_chi2(imu_check_fold(by_length[k], t0, 1 - p), folds[p]).mean;
    std::printf("  %7.3fs %6d | %10.2f %8.2f | %8.2f | %8.2f %8.2f %8.2f | ", a.intervals[k], white[k].count, white[k].mean, white[k].median,
                walked[k].mean, fitted[k].mean, fitted[k].median, fitted[k].p95);
    if (free_terms) std::printf("%9.2f", held[k]);
    std::printf("\n");
  }
  if (free_terms)
    std::printf("\n  held out: fitted on the intervals starting in even 2 s blocks, evaluated on the odd ones, and the reverse; mean of the two\n");

  if (!a.json.empty()) {
    JsonWriter j;
    j.begin_object().value("imu", a.imu).value("gt", a.gt).value("imu_yaml", a.imu_yaml).value("gravity", a.gravity).value("fit", a.fit);
    j.begin_object("noise")
        .value("gyro_noise_density", noise.gyro_noise_density)
        .value("accel_noise_density", noise.accel_noise_density)
        .value("gyro_random_walk", noise.gyro_random_walk)
        .value("accel_random_walk", noise.accel_random_walk)
        .end_object();
    model_json(j, "model", model);
    if (free_terms) {
      j.begin_array("fold_models");
      for (const auto& f : folds) {
        j.begin_object();
        for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) j.value(ImuErrorModel::term_name(k), f.term(k));
        j.end_object();
      }
      j.end_array();
    }
    j.begin_array("intervals");
    for (std::size_t k = 0; k < by_length.size(); ++k) {
      j.begin_object().value("length_s", a.intervals[k]);
      summary_json(j, "yaml", white[k]);
      summary_json(j, "yaml_walk", walked[k]);
      summary_json(j, "model", fitted[k]);
      if (free_terms) j.value("held_out_mean", held[k]);
      j.end_object();
    }
    j.end_array().end_object();
    write_json_file(a.json, j);
    spdlog::info("wrote {}", a.json);
  }
  return 0;
}

}  // namespace

Action register_imu_check(CLI::App& app) {
  auto a = std::make_shared<ImuCheckArgs>();
  app.add_option("--imu", a->imu, "IMU stream, EuRoC imu0/data.csv")->required()->check(CLI::ExistingFile);
  app.add_option("--gt", a->gt, "Reference states with velocity and biases, EuRoC state_groundtruth_estimate0/data.csv layout")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--imu-yaml", a->imu_yaml, "imu0/sensor.yaml with the noise densities (default: beside --imu)")->check(CLI::ExistingFile);
  app.add_option("--intervals", a->intervals, "Interval lengths [s]")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--fit", a->fit, "Fit all error terms, only the reference's (IMU terms from the options below), or none")
      ->check(CLI::IsMember({"all", "reference", "none"}))
      ->capture_default_str();
  app.add_option("--gravity", a->gravity, "Gravity magnitude [m/s^2], along -z of the world")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--ref-attitude", a->start.ref_attitude_rad, "Reference attitude error per state [rad] (start or fixed value)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--ref-velocity", a->start.ref_velocity_m_s, "Reference velocity error per state [m/s]")->check(CLI::NonNegativeNumber);
  app.add_option("--gyro-rate", a->start.gyro_rate_rad_s, "Gyro rate error, constant over an interval [rad/s]")->check(CLI::NonNegativeNumber);
  app.add_option("--accel-rate", a->start.accel_rate_m_s2, "Accelerometer rate error, constant over an interval [m/s^2]")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--accel-walk", a->start.accel_walk, "Accelerometer bias walk inside an interval [m/s^3/sqrt(Hz)] (default: sensor.yaml)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--json", a->json, "Write the results as JSON to this file");
  return [a] { return run_imu_check(*a); };
}

}  // namespace sulvio::tools
