// Pixel noise as a function of the frontend's quality signals, learned online. Observations fall into
// bins by camera, pyramid level at detection (0, 1, 2, 3+) and temporal KLT residual (at detection,
// below 2, 4, 8 DN, and above); each bin keeps a 2x2 error covariance from what it has seen, with
// exponential forgetting per window and a prior of `prior_weight` observations at prior_sigma_px.
// Errors beyond the chi^2(2) 99% gate of the bin's current covariance are left out (outliers are the
// robust loss' business), and the truncation's bias corrected (x 1.049).
//
// Two learners share it:
// - `quality` (beyond the paper): the errors are the window's residuals after each BA, each divided
//   by 1 - h/2, with h = tr(Omega_i J_i A^-1 J_i') the observation's leverage on its landmark
//   (A = sum_k J_k' Omega_k J_k), so that a residual's expected scatter matches the noise's.
// - `oracle` (simulated folders only): the errors are the true ones, measured pixel minus the true
//   projection from the simulator's truth API: the ceiling of what any learner could know from these
//   bins. mode `own` weights each observation by its own true error instead (|e|^2 / 2 + floor^2),
//   the ceiling of any per-observation weighting.
#pragma once

#include <array>
#include <memory>

#include "sulvio/learning/registry.hpp"

namespace sulvio::learning {

class QualityBins {
 public:
  static constexpr int kLevels = 4, kResidualBins = 5, kCount = 2 * kLevels * kResidualBins;
  QualityBins(double prior_sigma_px, double prior_weight, double forgetting);
  static int bin(const Observation& ob);
  /// The bin's covariance (px^2).
  Mat2 covariance(int bin) const;
  /// One error of an observation in bin b (gated against the bin's covariance before this window).
  void add(int bin, const Vec2& e);
  /// Ends a window: what it added joins the bins, older content decays by `forgetting`.
  void end_window();
  double count(int bin) const { return n_[static_cast<std::size_t>(bin)]; }

 private:
  double prior_var_, prior_weight_, forgetting_;
  std::array<Mat2, kCount> sum_, pending_sum_;
  std::array<double, kCount> n_{}, pending_n_{};
};

class QualityLearner final : public UncertaintyLearner {
 public:
  /// Options: prior_sigma_px (1.0), prior_weight (20 observations), forgetting (0.9 per window).
  explicit QualityLearner(LearnerOptions& options);
  std::string name() const override { return "quality"; }
  Mat2 information(const ObservationQuery& q) const override;
  void update(const Window& window) override;
  const QualityBins& bins() const { return bins_; }

 private:
  QualityBins bins_;
};

class OracleLearner final : public UncertaintyLearner {
 public:
  /// Options: mode (bins | own), floor_px (own: 0.02), prior_sigma_px, prior_weight, forgetting (as
  /// quality). Refuses to be made without the truth API.
  explicit OracleLearner(LearnerOptions& options);
  std::string name() const override { return "oracle"; }
  Mat2 information(const ObservationQuery& q) const override;
  void update(const Window& window) override;
  bool wants_updates() const override { return !own_; }

 private:
  std::shared_ptr<const ObservationTruth> truth_;
  bool own_;
  double floor_px_;
  QualityBins bins_;
};

}  // namespace sulvio::learning
