#include "sulvio/factors/imu_consistency.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "sulvio/core/assert.hpp"
#include "sulvio/core/factor.hpp"

namespace sulvio {

double& ImuErrorModel::term(int k) {
  SULVIO_ASSERT(k >= 0 && k < kNumTerms, "no such IMU error term");
  double* t[kNumTerms] = {&ref_attitude_rad, &ref_velocity_m_s, &gyro_rate_rad_s, &accel_rate_m_s2, &gyro_walk, &accel_walk, &ref_position_m};
  return *t[k];
}
double ImuErrorModel::term(int k) const { return const_cast<ImuErrorModel*>(this)->term(k); }
const char* ImuErrorModel::term_name(int k) {
  static const char* names[kNumTerms] = {"ref_attitude_rad", "ref_velocity_m_s", "gyro_rate_rad_s", "accel_rate_m_s2",
                                         "gyro_walk",        "accel_walk",       "ref_position_m"};
  SULVIO_ASSERT(k >= 0 && k < kNumTerms, "no such IMU error term");
  return names[k];
}

namespace {

int64_t median_period_ns(const std::vector<int64_t>& t) {
  std::vector<int64_t> d;
  d.reserve(t.size());
  for (std::size_t i = 1; i < t.size(); ++i) d.push_back(t[i] - t[i - 1]);
  if (d.empty()) return 0;
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return d[d.size() / 2];
}

// Covariance of the in-interval bias walk per unit density^2: the integral over [t0, t1] of G(t) G(t)',
// by the trapezoid rule on splits at every second IMU sample (G(t1) = 0: a step at the end moves
// nothing). The left-point sum would overstate it by ~30% on 0.05 s intervals.
void in_interval_walk(const std::vector<ImuSample>& imu, int64_t t0, int64_t t1, const Vec3& b_g, const Vec3& b_a,
                      const ImuNoise& noise, Mat9* walk_g, Mat9* walk_a) {
  std::vector<int64_t> splits{t0};
  auto it = std::upper_bound(imu.begin(), imu.end(), t0, [](int64_t x, const ImuSample& s) { return x < s.t_ns; });
  for (int n = 0; it != imu.end() && it->t_ns < t1; ++it, ++n)
    if (n % 2 == 1) splits.push_back(it->t_ns);
  splits.push_back(t1);
  std::vector<Eigen::Matrix<double, 9, 3>> Gg(splits.size(), Eigen::Matrix<double, 9, 3>::Zero()), Ga = Gg;
  Mat3 R_ij = Mat3::Identity();  // from the first split, which is t0
  for (std::size_t k = 0; k + 1 < splits.size(); ++k) {
    const ImuPreintegration kj = ImuPreintegration::integrate_window(imu, splits[k], t1, b_g, b_a, noise);
    if (k == 0) R_ij = kj.delta_R().matrix();
    const Mat3 R_ik = R_ij * kj.delta_R().matrix().transpose();  // dR_ij = dR_ik dR_kj
    Gg[k] << kj.d_R_d_bg(), R_ik * kj.d_v_d_bg(), R_ik * kj.d_p_d_bg();
    Ga[k] << Mat3::Zero(), R_ik * kj.d_v_d_ba(), R_ik * kj.d_p_d_ba();
  }
  walk_g->setZero();
  walk_a->setZero();
  for (std::size_t k = 0; k + 1 < splits.size(); ++k) {
    const double half_tau = 0.5 * static_cast<double>(splits[k + 1] - splits[k]) * 1e-9;
    *walk_g += half_tau * (Gg[k] * Gg[k].transpose() + Gg[k + 1] * Gg[k + 1].transpose());
    *walk_a += half_tau * (Ga[k] * Ga[k].transpose() + Ga[k + 1] * Ga[k + 1].transpose());
  }
}

}  // namespace

std::vector<ImuCheckInterval> make_imu_check_intervals(const std::vector<ImuSample>& imu, const std::vector<GroundTruthState>& states,
                                                       double interval_s, const ImuNoise& noise, const Vec3& gravity_w,
                                                       std::size_t* skipped_gaps) {
  SULVIO_ASSERT(interval_s > 0.0, "interval must be positive");
  if (skipped_gaps) *skipped_gaps = 0;
  std::vector<ImuCheckInterval> out;
  if (imu.size() < 2 || states.size() < 2) return out;
  std::vector<int64_t> ts, ti;
  for (const auto& s : states) ts.push_back(s.t_ns);
  for (const auto& s : imu) ti.push_back(s.t_ns);
  const int64_t ref_period = median_period_ns(ts), imu_period = median_period_ns(ti);
  const auto want = static_cast<int64_t>(std::llround(interval_s * 1e9));
  const int64_t longest = want + ref_period + ref_period / 2;
  std::size_t i = 0;
  while (i + 1 < states.size()) {
    // The state nearest to t_i + interval_s (not i itself).
    std::size_t j = i + 1;
    while (j < states.size() && states[j].t_ns - states[i].t_ns < want) ++j;
    if (j == states.size()) break;
    if (j > i + 1 && (states[i].t_ns + want) - states[j - 1].t_ns < states[j].t_ns - (states[i].t_ns + want)) --j;
    const GroundTruthState& a = states[i];
    const GroundTruthState& b = states[j];
    i = j;
    if (imu.front().t_ns > a.t_ns || imu.back().t_ns < b.t_ns) continue;
    // Skip an interval across a gap in the IMU (more than 4 periods, counted from the last sample at or
    // before t0 to the first at or after t1) or in the reference: interpolating across it is no test.
    const auto lo = std::upper_bound(ti.begin(), ti.end(), a.t_ns) - 1;
    const auto hi = std::lower_bound(ti.begin(), ti.end(), b.t_ns);
    // A reference gap shows as an interval much longer than asked, or, when the state before the
    // gap is nearer to t_i + interval_s, much shorter.
    bool gap = b.t_ns - a.t_ns > longest || b.t_ns - a.t_ns < want - 3 * ref_period / 4;
    for (auto p = lo; p != hi && !gap; ++p) gap = *(p + 1) - *p > 4 * imu_period;
    if (gap) {
      if (skipped_gaps) ++*skipped_gaps;
      continue;
    }

    auto pre = std::make_shared<ImuPreintegration>(ImuPreintegration::integrate_window(imu, a.t_ns, b.t_ns, a.b_g, a.b_a, noise));
    const ImuFactor f(pre, gravity_w);
    double Ti[kSE3AmbientDim], Tj[kSE3AmbientDim];
    store_se3(a.T_w_b, Ti);
    store_se3(b.T_w_b, Tj);
    Eigen::Matrix<double, 6, 1> bias;
    bias << a.b_g, a.b_a;
    const double* p[5] = {Ti, a.v_w.data(), bias.data(), Tj, b.v_w.data()};
    Eigen::Matrix<double, 9, 6, Eigen::RowMajor> JTi, JTj, Jb;
    Eigen::Matrix<double, 9, 3, Eigen::RowMajor> Jvi, Jvj;
    double* J[5] = {JTi.data(), Jvi.data(), Jb.data(), JTj.data(), Jvj.data()};
    ImuCheckInterval iv;
    if (!f.evaluate(p, iv.residual.data(), J)) continue;
    iv.t0_ns = a.t_ns;
    iv.t1_ns = b.t_ns;
    iv.covariance = pre->covariance();
    iv.d_r_d_T_i = JTi;
    iv.d_r_d_T_j = JTj;
    iv.d_r_d_v_i = Jvi;
    iv.d_r_d_v_j = Jvj;
    iv.d_r_d_bias = Jb;
    in_interval_walk(imu, a.t_ns, b.t_ns, a.b_g, a.b_a, noise, &iv.walk_gyro, &iv.walk_accel);
    out.push_back(iv);
  }
  return out;
}

std::vector<ImuCheckInterval> imu_check_fold(const std::vector<ImuCheckInterval>& intervals, int64_t t0_ns, int parity, double block_s) {
  SULVIO_ASSERT(block_s > 0.0 && (parity == 0 || parity == 1), "fold: positive block, parity 0 or 1");
  const auto block_ns = static_cast<int64_t>(std::llround(block_s * 1e9));
  std::vector<ImuCheckInterval> out;
  for (const auto& iv : intervals) {
    const int64_t x = iv.t0_ns - t0_ns;
    const int64_t block = x / block_ns - (x % block_ns != 0 && x < 0 ? 1 : 0);  // floor
    if (static_cast<int>(block & 1) == parity) out.push_back(iv);
  }
  return out;
}

Mat9 total_covariance(const ImuCheckInterval& iv, const ImuErrorModel& m) {
  Mat9 S = iv.covariance;
  const double att2 = m.ref_attitude_rad * m.ref_attitude_rad, vel2 = m.ref_velocity_m_s * m.ref_velocity_m_s;
  const auto Ai = iv.d_r_d_T_i.rightCols<3>(), Aj = iv.d_r_d_T_j.rightCols<3>();
  S += att2 * (Ai * Ai.transpose() + Aj * Aj.transpose());
  const auto Pi = iv.d_r_d_T_i.leftCols<3>(), Pj = iv.d_r_d_T_j.leftCols<3>();
  S += m.ref_position_m * m.ref_position_m * (Pi * Pi.transpose() + Pj * Pj.transpose());
  S += vel2 * (iv.d_r_d_v_i * iv.d_r_d_v_i.transpose() + iv.d_r_d_v_j * iv.d_r_d_v_j.transpose());
  const auto Bg = iv.d_r_d_bias.leftCols<3>(), Ba = iv.d_r_d_bias.rightCols<3>();
  S += m.gyro_rate_rad_s * m.gyro_rate_rad_s * Bg * Bg.transpose() + m.accel_rate_m_s2 * m.accel_rate_m_s2 * Ba * Ba.transpose();
  S += m.gyro_walk * m.gyro_walk * iv.walk_gyro + m.accel_walk * m.accel_walk * iv.walk_accel;
  return S;
}

double imu_check_chi2(const ImuCheckInterval& iv, const ImuErrorModel& m, Vec3* block_chi2) {
  // S >= C > 0: Cholesky without pivoting; a failure (C not positive definite) gives NaN.
  const Mat9 S = total_covariance(iv, m);
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  if (block_chi2)
    for (int b = 0; b < 3; ++b) {
      const Vec3 rb = iv.residual.segment<3>(3 * b);
      const Eigen::LLT<Mat3> L(S.block<3, 3>(3 * b, 3 * b));
      (*block_chi2)[b] = L.info() == Eigen::Success ? rb.dot(L.solve(rb)) : kNaN;
    }
  const Eigen::LLT<Mat9> L(S);
  return L.info() == Eigen::Success ? iv.residual.dot(L.solve(iv.residual)) : kNaN;
}

ImuChi2Summary summarize_imu_chi2(const std::vector<ImuCheckInterval>& intervals, const ImuErrorModel& m) {
  ImuChi2Summary s;
  if (intervals.empty()) {
    s.mean = s.median = s.p95 = s.sem = s.above_p95 = std::numeric_limits<double>::quiet_NaN();
    s.block_mean.setConstant(s.mean);
    return s;
  }
  constexpr double kChi2_9_p95 = 16.918977604620448;
  std::vector<double> c;
  for (const auto& iv : intervals) {
    Vec3 blocks;
    c.push_back(imu_check_chi2(iv, m, &blocks));
    s.mean += c.back();
    s.block_mean += blocks;
    s.above_p95 += c.back() > kChi2_9_p95 ? 1.0 : 0.0;
  }
  const auto n = static_cast<double>(c.size());
  s.count = static_cast<int>(c.size());
  s.mean /= n;
  s.block_mean /= n;
  s.above_p95 /= n;
  double ss = 0.0;
  for (const double x : c) ss += (x - s.mean) * (x - s.mean);
  s.sem = c.size() > 1 ? std::sqrt(ss / (n - 1.0) / n) : std::numeric_limits<double>::quiet_NaN();
  std::sort(c.begin(), c.end());
  s.median = c.size() % 2 ? c[c.size() / 2] : 0.5 * (c[c.size() / 2 - 1] + c[c.size() / 2]);
  // The smallest value with at least 95% of the sample at or below it.
  s.p95 = c[static_cast<std::size_t>(std::ceil(0.95 * n)) - 1];
  return s;
}

namespace {

double negative_log_likelihood(const std::vector<ImuCheckInterval>& intervals, const ImuErrorModel& m) {
  double f = 0.0;
  for (const auto& iv : intervals) {
    const Eigen::LLT<Mat9> L(total_covariance(iv, m));
    if (L.info() != Eigen::Success) return std::numeric_limits<double>::infinity();
    const Vec9 w = L.matrixL().solve(iv.residual);
    f += 0.5 * w.squaredNorm() + L.matrixLLT().diagonal().array().log().sum();
  }
  return f;
}

}  // namespace

ImuErrorFit fit_imu_error_model(const std::vector<ImuCheckInterval>& intervals, const ImuErrorModel& start, unsigned free_terms) {
  SULVIO_ASSERT(!intervals.empty(), "fit_imu_error_model: no intervals");
  // Starting values for free terms given as 0: small against EuRoC-class IMUs and Vicon-class references.
  constexpr double kDefault[ImuErrorModel::kNumTerms] = {1e-4, 1e-3, 1e-4, 1e-3, 1e-4, 1e-3, 1e-4};
  constexpr double kMinLog = -40.0, kMaxLog = 5.0;
  constexpr double kZero = 1e-6;  // relative to the default: no contribution left
  ImuErrorFit fit;
  ImuErrorModel& m = fit.model;
  m = start;
  double logs[ImuErrorModel::kNumTerms] = {};
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) {
    const bool free = (free_terms >> k) & 1u;
    if (free && !(m.term(k) > 0.0)) m.term(k) = kDefault[k];
    if (free) logs[k] = std::log(m.term(k));
  }
  fit.nll = negative_log_likelihood(intervals, m);
  SULVIO_ASSERT(std::isfinite(fit.nll), "fit_imu_error_model: the likelihood at the start is not finite (NaN residual?)");
  double h = 1.0;
  for (; fit.iterations < 500 && h > 1e-3; ++fit.iterations) {
    bool improved = false;
    for (int k = 0; k < ImuErrorModel::kNumTerms; ++k) {
      if (!((free_terms >> k) & 1u)) continue;
      for (const double d : {h, -h}) {
        const double y = std::clamp(logs[k] + d, kMinLog, kMaxLog);
        ImuErrorModel trial = m;
        trial.term(k) = std::exp(y);
        const double f = negative_log_likelihood(intervals, trial);
        if (f < fit.nll) {
          fit.nll = f, m = trial, logs[k] = y, improved = true;
          break;
        }
      }
    }
    if (!improved) h *= 0.5;
  }
  fit.converged = h <= 1e-3;
  for (int k = 0; k < ImuErrorModel::kNumTerms; ++k)
    if (((free_terms >> k) & 1u) && m.term(k) < kZero * kDefault[k]) {
      m.term(k) = 0.0;
      fit.at_zero |= 1u << k;
    }
  if (fit.at_zero) fit.nll = negative_log_likelihood(intervals, m);
  return fit;
}

}  // namespace sulvio
