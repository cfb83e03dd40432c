// The baseline learner of the paper: one fixed pixel sigma for every observation, Omega = I / sigma^2.
#pragma once

#include "sulvio/learning/registry.hpp"

namespace sulvio::learning {

class UniformLearner final : public UncertaintyLearner {
 public:
  /// Options: sigma_px (> 0; default 1.0).
  explicit UniformLearner(LearnerOptions& options);
  std::string name() const override { return "uniform"; }
  Mat2 information(const ObservationQuery&) const override { return info_; }
  bool wants_updates() const override { return false; }
  double sigma_px() const { return sigma_px_; }

 private:
  double sigma_px_;
  Mat2 info_;
};

}  // namespace sulvio::learning
