// sulvio imu-check: is the IMU factor consistent with an IMU stream and a ground truth with
// velocities and biases? Whitened residuals at the reference states for several interval lengths,
// first with sensor.yaml's white noise alone, then with the error model of
// factors/imu_consistency.hpp fitted by maximum likelihood, checked on held-out intervals.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <filesystem>
#include <memory>

#include "common/json_io.hpp"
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
  double gravity = 9.81, imu_shift_ms = 0.0;
  ImuErrorModel start;
  bool gave_imu_terms = false;  // --gyro-rate, --accel-rate and --accel-walk all given
};

constexpr unsigned kRefTerms = ImuErrorModel::kRefAttitude | ImuErrorModel::kRefVelocity | ImuErrorModel::kRefPosition;
constexpr unsigned kImuTerms = ImuErrorModel::kGyroRate | ImuErrorModel::kAccelRate | ImuErrorModel::kAccelWalk;  // the gyro walk is not identifiable over ~1 s

using nlohmann::ordered_json;

ordered_json summary_json(const ImuChi2Summary& s) {
  return {{"count", s.count},
          {"mean", s.mean},
          {"sem", s.sem},
          {"median", s.median},
          {"p95", s.p95},
          {"above_chi2_p95", s.above_p95},
          {"block_mean_R_v_p", ordered_json::array({s.block_mean[0], s.block_mean[1], s.block_mean[2]})}};
}

ordered_json model_json(const ImuErrorModel& m) {
  ordered_json j = ordered_json::object();
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) j[ImuErrorModel::term_name(k)] = m.term(k);
  return j;
}

void print_fit(const char* what, const ImuErrorFit& f) {
  std::printf("  %s:", what);
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) std::printf(" %s %.6g", ImuErrorModel::term_name(k), f.model.term(k));
  std::printf("\n    %d iterations%s", f.iterations, f.converged ? "" : ", NOT converged");
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k)
    if ((f.at_zero >> k) & 1u) std::printf(", %s at zero", ImuErrorModel::term_name(k));
  std::printf("\n");
}

int run_imu_check(ImuCheckArgs a) {
  if (a.fit == "reference" && !a.gave_imu_terms)
    throw std::invalid_argument("--fit reference keeps the IMU terms fixed: give --gyro-rate, --accel-rate and --accel-walk (e.g. from a --fit all run's JSON \"model\")");
  if (a.imu_yaml.empty()) {
    a.imu_yaml = (fs::path(a.imu).parent_path() / "sensor.yaml").string();
    if (!fs::exists(a.imu_yaml)) throw IoError(a.imu_yaml, "no sensor.yaml beside the IMU csv; give its noise densities with --imu-yaml");
  }
  const ImuCalibration calib = load_euroc_imu(a.imu_yaml);
  const ImuNoise noise = calib.noise;
  std::vector<ImuSample> imu = read_euroc_imu(a.imu);
  const auto shift_ns = static_cast<int64_t>(std::llround(a.imu_shift_ms * 1e6));
  for (auto& m : imu) m.t_ns += shift_ns;
  const std::vector<GroundTruthState> gt = read_euroc_groundtruth(a.gt);
  const Vec3 g(0.0, 0.0, -a.gravity);
  spdlog::info("{} IMU samples from {}, {} reference states from {}", imu.size(), a.imu, gt.size(), a.gt);

  std::vector<std::vector<ImuCheckInterval>> by_length;
  std::vector<ImuCheckInterval> all;
  for (const double len : a.intervals) {
    std::size_t gaps = 0;
    by_length.push_back(make_imu_check_intervals(imu, gt, len, noise, g, &gaps));
    if (gaps) spdlog::warn("{} intervals of {} s skipped: a gap of more than 4 IMU periods, or a missing reference state", gaps, len);
    all.insert(all.end(), by_length.back().begin(), by_length.back().end());
    if (by_length.back().empty()) spdlog::warn("no interval of {} s where the IMU covers the reference states", len);
  }
  if (all.empty()) throw IoError(a.gt, "the reference states and the IMU stream share no interval");
  int64_t t0 = all.front().t0_ns;
  for (const auto& iv : all) t0 = std::min(t0, iv.t0_ns);
  // Folds of alternate blocks, each at least twice the longest interval.
  const double block_s = std::max(2.0, 2.0 * *std::max_element(a.intervals.begin(), a.intervals.end()));

  ImuErrorModel walk;  // sensor.yaml's white noise and bias walk only
  walk.gyro_walk = noise.gyro_random_walk;
  walk.accel_walk = noise.accel_random_walk;
  ImuErrorModel start = a.start;
  if (!(start.gyro_walk > 0.0)) start.gyro_walk = noise.gyro_random_walk;
  if (!(start.accel_walk > 0.0)) start.accel_walk = noise.accel_random_walk;
  const unsigned free_terms = a.fit == "all" ? (kRefTerms | kImuTerms) : a.fit == "reference" ? kRefTerms : 0u;
  ImuErrorFit fit;
  fit.model = start;
  ImuErrorFit folds[2];
  bool fold_fitted[2] = {false, false};
  if (free_terms) {
    fit = fit_imu_error_model(all, start, free_terms);
    for (int p = 0; p < 2; ++p) {
      std::vector<ImuCheckInterval> train;
      for (const auto& v : by_length) {
        const auto part = imu_check_fold(v, t0, p, block_s);
        train.insert(train.end(), part.begin(), part.end());
      }
      fold_fitted[p] = !train.empty();
      if (fold_fitted[p]) folds[p] = fit_imu_error_model(train, start, free_terms);
    }
  }
  const ImuErrorModel& model = fit.model;

  std::printf("sulvio imu-check\n  imu  %s (%zu samples%s)\n  gt   %s (%zu states)\n  yaml %s\n", a.imu.c_str(), imu.size(),
              shift_ns ? ", stamps shifted" : "", a.gt.c_str(), gt.size(), a.imu_yaml.c_str());
  std::printf("  white noise: gyro %.6g rad/s/sqrt(Hz), accel %.6g m/s^2/sqrt(Hz); walk: gyro %.6g, accel %.6g; gravity %.6g\n",
              noise.gyro_noise_density, noise.accel_noise_density, noise.gyro_random_walk, noise.accel_random_walk, a.gravity);
  if (free_terms) {
    print_fit(a.fit == "all" ? "error model fitted on all intervals" : "reference terms fitted on all intervals, IMU terms given", fit);
    for (int p = 0; p < 2; ++p)
      if (fold_fitted[p]) print_fit(p == 0 ? "fitted on fold A (even blocks)" : "fitted on fold B (odd blocks)", folds[p]);
  } else {
    std::printf("  error model (given):");
    for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) std::printf(" %s %.6g", ImuErrorModel::term_name(k), model.term(k));
    std::printf("\n");
  }
  std::printf("\n  chi2 of the whitened residual, 9 dof (chi2(9): mean 9, median 8.34, p95 16.9)\n");
  std::printf("  %8s %8s %6s | %9s %8s | %8s | %8s %8s %8s %7s |", "interval", "mean dt", "n", "yaml mean", "median", "+walk", "model", "median",
              "p95", ">16.9");
  if (free_terms) std::printf(" %14s %14s", "held out: B", "A");
  std::printf("\n");
  const std::size_t n = by_length.size();
  std::vector<ImuChi2Summary> white(n), walked(n), fitted(n), held_a(n), held_b(n);
  std::vector<double> mean_dt(n, 0.0);
  auto cell = [](const ImuChi2Summary& h) {
    char buf[32];
    if (h.count == 0) return std::string("-");
    std::snprintf(buf, sizeof buf, "%.2f (%d)", h.mean, h.count);
    return std::string(buf);
  };
  for (std::size_t k = 0; k < n; ++k) {
    for (const auto& iv : by_length[k]) mean_dt[k] += iv.dt_s() / static_cast<double>(by_length[k].size());
    white[k] = summarize_imu_chi2(by_length[k], ImuErrorModel{});
    walked[k] = summarize_imu_chi2(by_length[k], walk);
    fitted[k] = summarize_imu_chi2(by_length[k], model);
    std::printf("  %7.3fs %7.4fs %6d | %9.2f %8.2f | %8.2f | %8.2f %8.2f %8.2f %6.1f%% |", a.intervals[k], mean_dt[k], white[k].count, white[k].mean,
                white[k].median, walked[k].mean, fitted[k].mean, fitted[k].median, fitted[k].p95, 100.0 * fitted[k].above_p95);
    if (free_terms) {
      // Fold A's model on fold B's intervals, and the reverse.
      held_b[k] = fold_fitted[0] ? summarize_imu_chi2(imu_check_fold(by_length[k], t0, 1, block_s), folds[0].model) : ImuChi2Summary{};
      held_a[k] = fold_fitted[1] ? summarize_imu_chi2(imu_check_fold(by_length[k], t0, 0, block_s), folds[1].model) : ImuChi2Summary{};
      std::printf(" %14s %14s", cell(held_b[k]).c_str(), cell(held_a[k]).c_str());
    }
    std::printf("\n");
  }
  if (free_terms)
    std::printf("\n  held out: folds A and B are the intervals starting in even and odd %.0f s blocks; B is scored with the model fitted on A,\n"
                "  A with the one fitted on B (mean chi2, intervals)\n",
                block_s);

  if (!a.json.empty()) {
    ordered_json j;
    j["imu"] = a.imu;
    j["gt"] = a.gt;
    j["imu_yaml"] = a.imu_yaml;
    j["gravity"] = a.gravity;
    j["imu_shift_ms"] = a.imu_shift_ms;
    j["fit"] = a.fit;
    j["fold_block_s"] = block_s;
    j["noise"] = {{"gyro_noise_density", noise.gyro_noise_density},
                  {"accel_noise_density", noise.accel_noise_density},
                  {"gyro_random_walk", noise.gyro_random_walk},
                  {"accel_random_walk", noise.accel_random_walk}};
    j["model"] = model_json(model);
    if (free_terms) {
      j["converged"] = fit.converged ? 1 : 0;
      if (fold_fitted[0]) j["fold_a_model"] = model_json(folds[0].model);
      if (fold_fitted[1]) j["fold_b_model"] = model_json(folds[1].model);
    }
    j["intervals"] = ordered_json::array();
    for (std::size_t k = 0; k < n; ++k) {
      ordered_json iv;
      iv["length_s"] = a.intervals[k];
      iv["mean_dt_s"] = mean_dt[k];
      iv["yaml"] = summary_json(white[k]);
      iv["yaml_walk"] = summary_json(walked[k]);
      iv["model"] = summary_json(fitted[k]);
      if (free_terms) {
        iv["held_out_b"] = summary_json(held_b[k]);
        iv["held_out_a"] = summary_json(held_a[k]);
      }
      j["intervals"].push_back(iv);
    }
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
  app.add_option("--imu-shift-ms", a->imu_shift_ms, "Add this to the IMU stamps [ms] (to probe a time offset)");
  auto* gr = app.add_option("--gyro-rate", a->start.gyro_rate_rad_s, "Gyro rate error, constant over an interval [rad/s] (start, or fixed with --fit reference)")
                 ->check(CLI::NonNegativeNumber);
  auto* ar = app.add_option("--accel-rate", a->start.accel_rate_m_s2, "Accelerometer rate error, constant over an interval [m/s^2] (start, or fixed)")
                 ->check(CLI::NonNegativeNumber);
  auto* aw = app.add_option("--accel-walk", a->start.accel_walk, "Accelerometer bias walk inside an interval [m/s^3/sqrt(Hz)] (start, or fixed)")
                 ->check(CLI::NonNegativeNumber);
  app.add_option("--gyro-walk", a->start.gyro_walk, "Gyro bias walk inside an interval [rad/s^2/sqrt(Hz)], never fitted (default: sensor.yaml)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--ref-attitude", a->start.ref_attitude_rad, "Reference attitude error per state [rad] (start, or fixed with --fit none)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--ref-velocity", a->start.ref_velocity_m_s, "Reference velocity error per state [m/s] (start, or fixed)")->check(CLI::NonNegativeNumber);
  app.add_option("--ref-position", a->start.ref_position_m, "Reference position error per state [m] (start, or fixed)")->check(CLI::NonNegativeNumber);
  app.add_option("--json", a->json, "Write the results as JSON to this file");
  return [a, gr, ar, aw] {
    a->gave_imu_terms = gr->count() > 0 && ar->count() > 0 && aw->count() > 0;
    return run_imu_check(*a);
  };
}

}  // namespace sulvio::tools
