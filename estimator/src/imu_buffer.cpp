#include "sulvio/estimator/imu_buffer.hpp"

#include <algorithm>
#include <cmath>

#include "sulvio/core/assert.hpp"

namespace sulvio::estimator {
namespace {
ImuSample interpolate(const ImuSample& a, const ImuSample& b, int64_t t) {
  if (t <= a.t_ns) return a;
  if (t >= b.t_ns) return b;
  const double u = static_cast<double>(t - a.t_ns) / static_cast<double>(b.t_ns - a.t_ns);
  ImuSample s;
  s.t_ns = t;
  s.gyro_rad_s = (1.0 - u) * a.gyro_rad_s + u * b.gyro_rad_s;
  s.accel_m_s2 = (1.0 - u) * a.accel_m_s2 + u * b.accel_m_s2;
  return s;
}
}  // namespace

bool ImuBuffer::add(const ImuSample& s) {
  if (!samples_.empty() && s.t_ns <= samples_.back().t_ns) return false;
  if (!s.gyro_rad_s.allFinite() || !s.accel_m_s2.allFinite()) return false;
  samples_.push_back(s);
  return true;
}

void ImuBuffer::drop_before(int64_t t_ns) {
  while (samples_.size() > 2 && samples_[1].t_ns <= t_ns) samples_.pop_front();
}

std::size_t ImuBuffer::index_at_or_before(int64_t t_ns) const {
  const auto it = std::upper_bound(samples_.begin(), samples_.end(), t_ns, [](int64_t t, const ImuSample& s) { return t < s.t_ns; });
  return it == samples_.begin() ? 0 : static_cast<std::size_t>(it - samples_.begin()) - 1;
}

bool ImuBuffer::covers(int64_t t0_ns, int64_t t1_ns) const {
  return !samples_.empty() && samples_.front().t_ns <= t0_ns && samples_.back().t_ns >= t1_ns;
}

double ImuBuffer::longest_gap_s(int64_t t0_ns, int64_t t1_ns) const {
  if (!covers(t0_ns, t1_ns)) return 0.0;
  int64_t gap = 0;
  for (std::size_t i = index_at_or_before(t0_ns); i + 1 < samples_.size() && samples_[i].t_ns < t1_ns; ++i)
    gap = std::max(gap, samples_[i + 1].t_ns - samples_[i].t_ns);
  return static_cast<double>(gap) * 1e-9;
}

std::vector<ImuSample> ImuBuffer::covering(int64_t t0_ns, int64_t t1_ns) const {
  std::vector<ImuSample> out;
  if (!covers(t0_ns, t1_ns)) return out;
  for (std::size_t i = index_at_or_before(t0_ns); i < samples_.size(); ++i) {
    out.push_back(samples_[i]);
    if (samples_[i].t_ns >= t1_ns) break;
  }
  return out;
}

void ImuBuffer::integrate(int64_t t0_ns, int64_t t1_ns, ImuPreintegration* pre) const {
  SULVIO_ASSERT(t1_ns > t0_ns && covers(t0_ns, t1_ns), "IMU interval not covered");
  std::size_t i = index_at_or_before(t0_ns);
  ImuSample prev = interpolate(samples_[i], samples_[std::min(i + 1, samples_.size() - 1)], t0_ns);
  for (++i; i < samples_.size() && samples_[i].t_ns < t1_ns; ++i) {
    const ImuSample& s = samples_[i];
    pre->integrate(static_cast<double>(s.t_ns - prev.t_ns) * 1e-9, prev.gyro_rad_s, prev.accel_m_s2, s.gyro_rad_s, s.accel_m_s2);
    prev = s;
  }
  // covers() guarantees a sample at or after t1, so i is valid and i - 1 precedes t1.
  const ImuSample last = interpolate(samples_[i - 1], samples_[i], t1_ns);
  if (t1_ns > prev.t_ns)
    pre->integrate(static_cast<double>(t1_ns - prev.t_ns) * 1e-9, prev.gyro_rad_s, prev.accel_m_s2, last.gyro_rad_s, last.accel_m_s2);
}

void ImuBuffer::statistics(int64_t t0_ns, int64_t t1_ns, Vec3* gyro_mean, Vec3* accel_mean, double* gyro_std, double* accel_std) const {
  Vec3 sg = Vec3::Zero(), sa = Vec3::Zero(), qg = Vec3::Zero(), qa = Vec3::Zero();
  int n = 0;
  for (const ImuSample& s : samples_) {
    if (s.t_ns < t0_ns || s.t_ns > t1_ns) continue;
    sg += s.gyro_rad_s, sa += s.accel_m_s2;
    qg += s.gyro_rad_s.cwiseAbs2(), qa += s.accel_m_s2.cwiseAbs2();
    ++n;
  }
  if (n == 0) {
    *gyro_mean = *accel_mean = Vec3::Zero();
    *gyro_std = *accel_std = 0.0;
    return;
  }
  *gyro_mean = sg / n;
  *accel_mean = sa / n;
  *gyro_std = std::sqrt(std::max(0.0, (qg / n - gyro_mean->cwiseAbs2()).sum()));
  *accel_std = std::sqrt(std::max(0.0, (qa / n - accel_mean->cwiseAbs2()).sum()));
}

}  // namespace sulvio::estimator
