// The paper's Phase 2 (Algorithms 1 and 2): after each window BA, the empirical covariance of each
// landmark's per-view back-projected positions around its optimized position (multiview_covariance(),
// full 3x3 by default), kept by landmark id and mapped to pixels in the forward pass of the next BA
// and of every tracked frame. Landmarks with fewer than min_observations inlier views, and landmarks
// not yet through a BA, get the fallback: Phase 1 (geometric) or I / sigma_px^2.
#pragma once

#include <unordered_map>

#include "sulvio/learning/pixel_covariance.hpp"
#include "sulvio/learning/registry.hpp"

namespace sulvio::learning {

class MultiviewLearner final : public UncertaintyLearner {
 public:
  /// Options: min_observations (3), covariance (full | diagonal), fallback (geometric | uniform),
  /// sigma_px (the fallback's pixel noise; 1.0), alternations (1: Algorithm 2's inner loop count),
  /// lambda (0), min_sigma_px (0.2: the floor of the tracking noise that the oracle measures on the
  /// simulated sequences; a scatter of 3 to 10 back-projections that happen to agree must not claim
  /// less; docs/learning.md has the sweep), max_sigma_px (20).
  explicit MultiviewLearner(LearnerOptions& options);
  std::string name() const override { return "multiview"; }
  Mat2 information(const ObservationQuery& query) const override;
  void landmark_information(const Landmark& landmark, const Rig& rig, std::vector<Mat2>* out) const override;
  void update(const Window& window) override;
  int alternations() const override { return alternations_; }
  void reset() override { sigma_.clear(); }

  /// The learned covariance of a landmark (nullptr if none).
  const Mat3* covariance(std::uint64_t landmark_id) const;

 private:
  int min_observations_, alternations_;
  bool diagonal_, fallback_geometric_;
  double sigma_px_;
  PixelMapping map_;
  std::unordered_map<std::uint64_t, Mat3> sigma_;
};

}  // namespace sulvio::learning
