// The paper's Phase 1: uncertainty from triangulation geometry. The pixel noise sigma_px propagated
// through the landmark's views (stereo and multi-view alike: every observation in the window) gives
// its world covariance Sigma_j = (sum_k J_k' J_k)^-1 sigma^2, which pixel_covariance.hpp maps to each
// observation's information. Needs no backward pass: the views' poses come with the query.
#pragma once

#include "sulvio/learning/pixel_covariance.hpp"
#include "sulvio/learning/registry.hpp"

namespace sulvio::learning {

class GeometricLearner final : public UncertaintyLearner {
 public:
  /// Options: sigma_px (pixel noise propagated; 1.0), lambda (0), min_sigma_px (0.05), max_sigma_px (20).
  /// A landmark whose views do not fix it gets I / sigma_px^2.
  explicit GeometricLearner(LearnerOptions& options);
  std::string name() const override { return "geometric"; }
  Mat2 information(const ObservationQuery& query) const override;
  void landmark_information(const Landmark& landmark, const Rig& rig, std::vector<Mat2>* out) const override;
  bool wants_updates() const override { return false; }

 private:
  double sigma_px_;
  PixelMapping map_;
};

/// The pixel mapping options (lambda, min_sigma_px, max_sigma_px) with their defaults, for learners
/// that share them.
PixelMapping read_pixel_mapping(LearnerOptions& options, double default_min_sigma_px);

}  // namespace sulvio::learning
