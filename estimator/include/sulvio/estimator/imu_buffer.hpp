// The IMU samples received so far, and what the pipelines ask of them: preintegration over an
// interval, and whether the interval is covered without a gap too long to bridge.
#pragma once

#include <deque>
#include <string>
#include <vector>

#include "sulvio/core/sensors.hpp"
#include "sulvio/factors/imu_preintegration.hpp"

namespace sulvio::estimator {

class ImuBuffer {
 public:
  /// Append a sample. Samples must come in increasing time; a sample at or before the last one is
  /// refused (false) and left out.
  bool add(const ImuSample& s);
  /// Forget samples older than t_ns (keeping one at or before it).
  void drop_before(int64_t t_ns);

  bool empty() const { return samples_.empty(); }
  int64_t first_ns() const { return samples_.front().t_ns; }
  int64_t last_ns() const { return samples_.back().t_ns; }
  /// True if samples exist at or before t0 and at or after t1.
  bool covers(int64_t t0_ns, int64_t t1_ns) const;
  /// Longest gap between consecutive samples that touch [t0, t1], s (0 if not covered).
  double longest_gap_s(int64_t t0_ns, int64_t t1_ns) const;
  /// Samples from the last one at or before t0 to the first one at or after t1 (covers() first).
  std::vector<ImuSample> covering(int64_t t0_ns, int64_t t1_ns) const;

  /// Integrate [t0, t1] into pre (appending steps; the sample values are interpolated at both ends).
  /// Contract: covers(t0, t1) and t1 > t0.
  void integrate(int64_t t0_ns, int64_t t1_ns, ImuPreintegration* pre) const;
  /// Mean and standard deviation (norm of the per-axis stds) of gyro and accelerometer over [t0, t1].
  void statistics(int64_t t0_ns, int64_t t1_ns, Vec3* gyro_mean, Vec3* accel_mean, double* gyro_std, double* accel_std) const;

 private:
  std::size_t index_at_or_before(int64_t t_ns) const;
  std::deque<ImuSample> samples_;
};

}  // namespace sulvio::estimator
