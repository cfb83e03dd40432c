#include "sulvio/learning/binned.hpp"

#include "sulvio/learning/pixel_covariance.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace sulvio::learning {
namespace {

// chi^2(2) 99% quantile, and the mean of chi^2(2) truncated there relative to its full mean (2):
// E[x | x < c] = 2 - c e^{-c/2} / (1 - e^{-c/2}) for x ~ chi^2(2).
constexpr double kGate = 9.2103;
const double kTruncationCorrection = 2.0 / (2.0 - kGate * std::exp(-kGate / 2) / (1.0 - std::exp(-kGate / 2)));

Mat2 safe_inverse(const Mat2& C) {
  const Mat2 S = 0.5 * (C + C.transpose());
  const Eigen::LLT<Mat2> llt(S);
  if (llt.info() != Eigen::Success || !S.allFinite()) return Mat2::Identity();
  return llt.solve(Mat2::Identity());
}

}  // namespace

QualityBins::QualityBins(double prior_sigma_px, double prior_weight, double forgetting)
    : prior_var_(prior_sigma_px * prior_sigma_px), prior_weight_(prior_weight), forgetting_(forgetting) {
  sum_.fill(Mat2::Zero());
  pending_sum_.fill(Mat2::Zero());
}

int QualityBins::bin(const Observation& ob) {
  const double lvl = ob.quality[QualitySignal::kPyramidLevel];
  const int level = std::isfinite(lvl) ? std::clamp(static_cast<int>(lvl), 0, kLevels - 1) : 0;
  const double r = ob.quality[QualitySignal::kKltResidual];
  int rb = 0;  // at detection (or unknown)
  if (std::isfinite(r) && r > 0.0) rb = r < 2.0 ? 1 : r < 4.0 ? 2 : r < 8.0 ? 3 : 4;
  const int cam = ob.camera == 1 ? 1 : 0;
  return (cam * kLevels + level) * kResidualBins + rb;
}

Mat2 QualityBins::covariance(int b) const {
  const auto i = static_cast<std::size_t>(b);
  return (sum_[i] + prior_weight_ * prior_var_ * Mat2::Identity()) / (n_[i] + prior_weight_);
}

void QualityBins::add(int b, const Vec2& e) {
  if (!e.allFinite()) return;
  const auto i = static_cast<std::size_t>(b);
  if (e.dot(safe_inverse(covariance(b)) * e) > kGate) return;
  pending_sum_[i] += kTruncationCorrection * e * e.transpose();
  pending_n_[i] += 1.0;
}

void QualityBins::end_window() {
  for (std::size_t i = 0; i < sum_.size(); ++i) {
    sum_[i] = forgetting_ * sum_[i] + pending_sum_[i];
    n_[i] = forgetting_ * n_[i] + pending_n_[i];
    pending_sum_[i].setZero();
    pending_n_[i] = 0.0;
  }
}

namespace {
QualityBins read_bins(LearnerOptions& o) {
  const double sigma = o.number("prior_sigma_px", 1.0, 1e-3, 1e3);
  const double weight = o.number("prior_weight", 20.0, 1e-3, 1e9);
  const double forgetting = o.number("forgetting", 0.9, 0.0, 1.0);
  return QualityBins(sigma, weight, forgetting);
}
}  // namespace

QualityLearner::QualityLearner(LearnerOptions& o) : bins_(read_bins(o)) {}

Mat2 QualityLearner::information(const ObservationQuery& q) const { return safe_inverse(bins_.covariance(QualityBins::bin(q.observation))); }

void QualityLearner::update(const Window& w) {
  for (const Landmark& lm : w.landmarks) {
    // The landmark's normal matrix under the current weights, for the leverages.
    const std::size_t n = lm.observations.size();
    std::vector<Eigen::Matrix<double, 2, 3>> J(n);
    std::vector<Mat2> omega(n);
    std::vector<bool> ok(n, false);
    Mat3 A = Mat3::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      const Observation& ob = lm.observations[i];
      if (!w.rig || ob.camera < 0 || ob.camera > 1 || !w.rig->camera[ob.camera] || !point_jacobian(*w.rig->camera[ob.camera], ob.T_w_c, lm.p_w, &J[i]))
        continue;
      omega[i] = safe_inverse(bins_.covariance(QualityBins::bin(ob)));
      A += J[i].transpose() * omega[i] * J[i];
      ok[i] = true;
    }
    const Eigen::LDLT<Mat3> ldlt(A);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 0.0)) continue;
    for (std::size_t i = 0; i < n; ++i) {
      const Observation& ob = lm.observations[i];
      if (!ok[i] || !ob.inlier || !ob.residual_px.allFinite()) continue;
      const double h = (omega[i] * J[i] * ldlt.solve(J[i].transpose())).trace();
      const double shrink = 1.0 - std::clamp(h, 0.0, 1.8) / 2.0;
      bins_.add(QualityBins::bin(ob), ob.residual_px / std::sqrt(shrink));
    }
  }
  bins_.end_window();
}

OracleLearner::OracleLearner(LearnerOptions& o)
    : truth_(o.context().truth),
      own_(o.choice("mode", "bins", {"bins", "own"}) == "own"),
      floor_px_(o.number("floor_px", 0.02, 1e-4, 10.0)),
      bins_(read_bins(o)) {
  if (!truth_) o.refuse("needs the simulator's truth (a simulated folder with mav0/sim/)");
}

Mat2 OracleLearner::information(const ObservationQuery& q) const {
  if (own_) {
    if (const auto p = truth_->true_pixel(q.landmark, q.observation)) {
      const double e2 = (q.observation.uv - *p).squaredNorm();
      return Mat2::Identity() / (0.5 * e2 + floor_px_ * floor_px_);
    }
  }
  return safe_inverse(bins_.covariance(QualityBins::bin(q.observation)));
}

void OracleLearner::update(const Window& w) {
  for (const Landmark& lm : w.landmarks)
    for (const Observation& ob : lm.observations)
      if (const auto p = truth_->true_pixel(lm, ob)) bins_.add(QualityBins::bin(ob), ob.uv - *p);
  bins_.end_window();
}

}  // namespace sulvio::learning
