// The IMU factor on real EuRoC IMU data, at ground-truth states (issue 5). With the white-noise
// densities of imu0/sensor.yaml alone the whitened residuals are far from chi2(9) (mean ~670 over
// 0.5 s), and they grow with the interval length, on both the official ground truth and OpenVINS'
// vicon2gt re-estimate. The errors-in-variables model of factors/imu_consistency.hpp, fitted on half
// of the time, must hold on the other half, and its rate and walk terms must carry over to another
// sequence with another ground truth.
#include <filesystem>
#include <sstream>
#include <string>

#include "common/numeric.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/factors/imu_consistency.hpp"

using namespace sulvio;
namespace fs = std::filesystem;

namespace {

const fs::path kData = fs::path(SULVIO_DATA_DIR) / "euroc";
const ImuNoise kEurocNoise{1.6968e-04, 2.0e-3, 1.9393e-05, 3.0e-3};  // imu0/sensor.yaml
const double kLengths[] = {0.05, 0.1, 0.25, 0.5, 1.0};

// The terms fitted on real data: reference attitude and velocity errors, the rate errors, and the
// accelerometer's walk. The gyro walk stays at the yaml density: over <= 1 s it is not identifiable.
constexpr unsigned kRef = ImuErrorModel::kRefAttitude | ImuErrorModel::kRefVelocity | ImuErrorModel::kRefPosition;
constexpr unsigned kImu = ImuErrorModel::kGyroRate | ImuErrorModel::kAccelRate | ImuErrorModel::kAccelWalk;

ImuErrorModel yaml_walk() {
  ImuErrorModel m;
  m.gyro_walk = kEurocNoise.gyro_random_walk;
  m.accel_walk = kEurocNoise.accel_random_walk;
  return m;
}

struct Sequence {
  std::vector<ImuSample> imu;
  std::vector<GroundTruthState> gt;
  std::vector<std::vector<ImuCheckInterval>> by_length;  // one list per kLengths entry
};

Sequence load(const fs::path& imu_csv, const fs::path& gt_csv, const Vec3& gravity = default_gravity(), int64_t imu_shift_ns = 0) {
  Sequence s;
  s.imu = read_euroc_imu(imu_csv);
  for (auto& m : s.imu) m.t_ns += imu_shift_ns;
  s.gt = read_euroc_groundtruth(gt_csv);
  for (const double len : kLengths) s.by_length.push_back(make_imu_check_intervals(s.imu, s.gt, len, kEurocNoise, gravity));
  return s;
}

Sequence v1_02(const Vec3& gravity = default_gravity(), int64_t imu_shift_ns = 0) {
  return load(kData / "V1_02_imu_gt" / "imu0.csv", kData / "V1_02_imu_gt" / "groundtruth.csv", gravity, imu_shift_ns);
}

std::vector<ImuCheckInterval> all_lengths(const Sequence& s, int64_t t0_ns = 0, int parity = -1) {
  std::vector<ImuCheckInterval> out;
  for (const auto& v : s.by_length) {
    const auto part = parity < 0 ? v : imu_check_fold(v, t0_ns, parity);
    out.insert(out.end(), part.begin(), part.end());
  }
  return out;
}

std::string describe(const ImuErrorModel& m) {
  std::ostringstream o;
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) o << (k ? ", " : "") << ImuErrorModel::term_name(k) << " " << m.term(k);
  return o.str();
}

// Upper bounds on the fitted terms: about 1.5x what the unbroken model gives on this data
// (measured: 8e-5 rad, 1.1e-3 m/s, 1.65e-3 rad/s, 0.035 m/s^2, 0.040-0.054 m/s^3/sqrt(Hz)). A broken
// factor or input is absorbed by inflating them: gravity 1% off gives accel_rate 0.062, the IMU 5 ms
// late gives gyro_rate 4.2e-3 (see the last test).
bool within_bounds(const ImuErrorModel& m) {
  return m.ref_attitude_rad < 1.5e-4 && m.ref_velocity_m_s < 2e-3 && m.gyro_rate_rad_s < 2.5e-3 && m.accel_rate_m_s2 < 0.05 && m.accel_walk < 0.1;
}

}  // namespace

TEST_CASE("Real V1_02 IMU: the fitted error model predicts held-out intervals", "[factors][imu][real]") {
  const Sequence s = v1_02();
  REQUIRE(s.by_length[0].size() >= 700);
  REQUIRE(s.by_length[3].size() >= 70);
  const auto white = summarize_imu_chi2(s.by_length[3], ImuErrorModel{});
  const auto walk = summarize_imu_chi2(s.by_length[3], yaml_walk());
  WARN("V1_02, " << white.count << " intervals of 0.5 s at the ground truth, sensor.yaml densities: mean chi2 " << white.mean
                 << ", median " << white.median << " (dof 9; R/v/p blocks " << white.block_mean.transpose() << "); with the in-interval walk "
                 << walk.mean);
  // The reason for the error model: with the yaml densities alone nearly every interval is beyond
  // chi2(9)'s 95% quantile (5% for a consistent model), and the median is 60x chi2(9)'s (8.34).
  CHECK(white.above_p95 > 0.9);
  CHECK(white.median > 10.0 * 8.34);
  // And no more than that: the mean, 671.3 when measured (sem 61 over these 77 intervals), within 3
  // standard errors; a broken factor is far beyond (gravity's sign: ~1e7, degrees for radians: ~1e6).
  INFO("sem " << white.sem);
  CHECK(std::abs(white.mean - 671.3) < 3.0 * white.sem);

  SECTION("other times: two folds of alternate 2 s blocks, each checked on its own") {
    const int64_t t0 = s.by_length[0].front().t0_ns;
    for (int parity = 0; parity < 2; ++parity) {
      const ImuErrorFit fit = fit_imu_error_model(all_lengths(s, t0, parity), yaml_walk(), kRef | kImu);
      WARN("fold " << parity << ": " << describe(fit.model) << (fit.converged ? "" : " (not converged)"));
      CHECK(fit.converged);
      CHECK(within_bounds(fit.model));
      for (std::size_t k = 0; k < std::size(kLengths); ++k) {
        const auto h = summarize_imu_chi2(imu_check_fold(s.by_length[k], t0, 1 - parity), fit.model);
        WARN("  held out, " << kLengths[k] << " s: " << h.count << " intervals, mean chi2 " << h.mean << " +- " << h.sem << ", median "
                            << h.median << ", p95 " << h.p95 << ", above 16.9: " << h.above_p95 << " (chi2(9): 9, 8.34, 16.9, 0.05)");
        // Held out in time, the model must hold to within 3 empirical standard errors plus 25% (the
        // second fold's 2 s blocks hold faster motion: 13.8 +- 2.7 at 0.5 s, 14.1 +- 4.9 at 1 s). The
        // tails are heavier than chi2(9): 5-17% above its 95% quantile.
        CHECK(std::abs(h.mean - 9.0) < 3.0 * h.sem + 0.25 * 9.0);
        CHECK(h.above_p95 < 0.2);
      }
    }
  }
  SECTION("other lengths: fitted on 0.05-0.25 s, predicting 0.5 and 1 s") {
    std::vector<ImuCheckInterval> shorter;
    for (int k = 0; k < 3; ++k) shorter.insert(shorter.end(), s.by_length[k].begin(), s.by_length[k].end());
    const ImuErrorFit fit = fit_imu_error_model(shorter, yaml_walk(), kRef | kImu);
    WARN("fitted on 0.05-0.25 s: " << describe(fit.model));
    for (int k = 3; k < 5; ++k) {
      const auto h = summarize_imu_chi2(s.by_length[k], fit.model);
      WARN("  predicted, " << kLengths[k] << " s: " << h.count << " intervals, mean chi2 " << h.mean << " +- " << h.sem << ", median "
                           << h.median << ", above 16.9: " << h.above_p95);
      // A limit of the model, reported in docs/imu.md and checked so that the doc cannot go stale:
      // fitted on 0.05-0.25 s, the accelerometer walk goes to zero, and 0.5 / 1 s come out at 24.7 +-
      // 3.8 / 110.7 +- 33.3, each more than 3 standard errors above 9: the model describes the
      // lengths it was fitted on and does not extrapolate to longer ones.
      CHECK(h.mean - 9.0 > 3.0 * h.sem);
    }
  }
}

TEST_CASE("Real IMU: the error model fitted on V1_02 carries over to V1_01 and OpenVINS' vicon2gt", "[factors][imu][real]") {
  // The IMU's terms come from V1_02 and the official ground truth; on another sequence, with a ground
  // truth estimated another way, only the reference's own terms are refitted.
  const Sequence s2 = v1_02();
  const ImuErrorModel imu_terms = fit_imu_error_model(all_lengths(s2), yaml_walk(), kRef | kImu).model;
  const Sequence s1 = load(kData / "V1_01_easy" / "imu0_300s-330s.csv", kData / "V1_01_easy" / "groundtruth_vicon2gt.csv");
  const ImuErrorModel m = fit_imu_error_model(all_lengths(s1), imu_terms, kRef).model;
  WARN("V1_02: " << describe(imu_terms) << "\nV1_01/vicon2gt, reference terms refitted: " << describe(m));
  CHECK(within_bounds(imu_terms));
  for (std::size_t k = 0; k < std::size(kLengths); ++k) {
    const auto white = summarize_imu_chi2(s1.by_length[k], ImuErrorModel{});
    const auto h = summarize_imu_chi2(s1.by_length[k], m);
    WARN("V1_01, " << kLengths[k] << " s: " << h.count << " intervals, sensor.yaml alone " << white.mean << ", model: mean chi2 " << h.mean
                   << ", median " << h.median << ", p95 " << h.p95);
    // Measured 5.4-10.0 (sem 0.2-1.4). Overconfident (above 9) by at most the held-out bound of the
    // first test, 3 standard errors plus 25%; conservative by at most 1.7x: the V1_02 terms
    // overpredict V1_01's short intervals (5.4 and 5.7 at 0.05 and 0.1 s), which is the safe side.
    INFO("sem " << h.sem);
    CHECK(h.mean < 9.0 + 3.0 * h.sem + 0.25 * 9.0);
    CHECK(h.mean > 9.0 / 1.7);
  }
}

TEST_CASE("Real V1_02 IMU: a broken model or input pushes the fitted terms out of bounds", "[factors][imu][real]") {
  SECTION("gravity 1% too strong") {
    const Sequence s = v1_02(1.01 * default_gravity());
    const ImuErrorModel m = fit_imu_error_model(all_lengths(s), yaml_walk(), kRef | kImu).model;
    INFO(describe(m));
    CHECK_FALSE(within_bounds(m));
  }
  SECTION("IMU stamps 5 ms late") {
    const Sequence s = v1_02(default_gravity(), 5'000'000);
    const ImuErrorModel m = fit_imu_error_model(all_lengths(s), yaml_walk(), kRef | kImu).model;
    INFO(describe(m));
    CHECK_FALSE(within_bounds(m));
  }
}

TEST_CASE("IMU consistency intervals: none across a gap in the IMU, none beyond its ends", "[factors][imu]") {
  auto imu = read_euroc_imu(kData / "V1_02_imu_gt" / "imu0.csv");
  const auto gt = read_euroc_groundtruth(kData / "V1_02_imu_gt" / "groundtruth.csv");
  const int64_t gap0 = imu[2000].t_ns, gap1 = imu[2030].t_ns;  // drop 0.15 s
  imu.erase(imu.begin() + 2001, imu.begin() + 2030);
  std::size_t skipped = 0;
  const auto v = make_imu_check_intervals(imu, gt, 0.5, kEurocNoise, default_gravity(), &skipped);
  CHECK(skipped >= 1);  // 2 when an interval boundary falls inside the gap
  CHECK(skipped <= 2);
  REQUIRE(!v.empty());
  for (const auto& iv : v) {
    CHECK((iv.t1_ns <= gap0 || iv.t0_ns >= gap1));
    CHECK(iv.t0_ns >= imu.front().t_ns);
    CHECK(iv.t1_ns <= imu.back().t_ns);
    CHECK(iv.dt_s() == Approx(0.5).margin(0.0125));
  }

  // A missing stretch of reference states (0.5 s of the 40 Hz rows) must not give a long interval
  // filed under the short length.
  auto holed = gt;
  holed.erase(holed.begin() + 400, holed.begin() + 420);
  const auto w = make_imu_check_intervals(read_euroc_imu(kData / "V1_02_imu_gt" / "imu0.csv"), holed, 0.05, kEurocNoise, default_gravity(), &skipped);
  CHECK(skipped >= 1);  // 2 when the state before the hole is the nearest to t_i + 0.05 s
  CHECK(skipped <= 2);
  for (const auto& iv : w) CHECK(iv.dt_s() == Approx(0.05).margin(1e-4));
}
