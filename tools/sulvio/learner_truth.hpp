// The simulator's truth for the learners, and a check of what a learner claims against it:
// - SimulatedTruth: learning::ObservationTruth over a simulated folder's truth API. The scene point a
//   landmark stands for is the surface under its first observation in the window (the feature's pixel
//   at the keyframe it was first seen in), fixed from then on; its true projection into any
//   observation is the simulator's projection at that observation's camera and stamp.
// - CalibrationRecorder: wraps a learner, passes everything through, and compares every information
//   it returns with the true error of that observation (NEES e' Omega e, ideal mean 2), split into the
//   window's and the tracking's queries (the observation that defines a landmark's true point is left
//   out), and every window landmark's solver covariance with its true
//   position (NEES, ideal 3). The mean NEES is dominated by the few gross errors the robust loss and
//   the gates deal with (a KLT track that slid to another surface); the median (ideal 1.386 for
//   chi^2(2), 2.366 for chi^2(3)) and the share inside the 95% bound describe the bulk. `sulvio run --truth-calibration` writes the result into summary.json.
#pragma once

#include <array>
#include <memory>
#include <mutex>
#include <unordered_map>
#include <vector>

#include "sim/simulation.hpp"
#include "sulvio/learning/learner.hpp"

namespace sulvio::tools {

class SimulatedTruth final : public learning::ObservationTruth {
 public:
  explicit SimulatedTruth(std::shared_ptr<const sim::Simulation> sim) : sim_(std::move(sim)) {}
  std::optional<Vec2> true_pixel(const learning::Landmark& landmark, const learning::Observation& observation) const override;
  std::optional<Vec3> true_point(const learning::Landmark& landmark) const override;
  bool is_reference(const learning::Landmark& landmark, const learning::Observation& observation) const override;
  const sim::Simulation& simulation() const { return *sim_; }

 private:
  struct Point {
    std::optional<Vec3> p_w;
    int64_t t_ns;  ///< the defining observation
    int camera;
  };
  const Point* point(const learning::Landmark& landmark) const;
  std::shared_ptr<const sim::Simulation> sim_;
  mutable std::mutex m_;
  mutable std::unordered_map<std::uint64_t, Point> points_;
};

/// Sums of one kind of query.
struct CalibrationStats {
  std::size_t count = 0, within95 = 0;
  std::vector<float> nees;       ///< every value, for the median (robust to the tails the mean is not)
  double median_nees() const;
  double nees_sum = 0.0;
  double true_var_sum = 0.0;     ///< |e|^2 / dim
  double claimed_var_sum = 0.0;  ///< trace(Omega^-1) / dim
  void add(double nees, double bound95, double true_var, double claimed_var);
};

class CalibrationRecorder final : public learning::UncertaintyLearner {
 public:
  /// Claimed sigma bins (px, upper edges) of the reliability table: does a smaller claimed sigma go
  /// with a smaller true error?
  static constexpr std::array<double, 8> kSigmaEdges{0.05, 0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 1e300};
  CalibrationRecorder(std::unique_ptr<learning::UncertaintyLearner> inner, std::shared_ptr<const SimulatedTruth> truth);

  std::string name() const override { return inner_->name(); }
  learning::Mat2 information(const learning::ObservationQuery& q) const override;
  void update(const learning::Window& w) override;
  bool wants_updates() const override { return true; }
  bool wants_landmark_covariances() const override { return true; }
  int alternations() const override { return inner_->alternations(); }

  struct Result {
    CalibrationStats window, tracking, landmarks;
    std::array<CalibrationStats, kSigmaEdges.size()> window_by_sigma;
    std::size_t no_truth = 0;  ///< queries whose truth is unknown
  };
  Result result() const;

 private:
  std::unique_ptr<learning::UncertaintyLearner> inner_;
  std::shared_ptr<const SimulatedTruth> truth_;
  mutable std::mutex m_;
  mutable Result r_;
};

/// True if the query weights one of its landmark's own window observations (the window's forward
/// pass), false for a tracked frame's observation.
bool is_window_query(const learning::ObservationQuery& q);

/// Wraps a learner and keeps what it returns for the tracking's cam0 observations, frame by frame,
/// for `sulvio run --debug-images` (the ellipse pictures).
class EllipseTap final : public learning::UncertaintyLearner {
 public:
  struct Entry {
    int64_t t_ns;
    Vec2 uv;
    learning::Mat2 omega;
  };
  explicit EllipseTap(std::unique_ptr<learning::UncertaintyLearner> inner) : inner_(std::move(inner)) {}
  std::string name() const override { return inner_->name(); }
  learning::Mat2 information(const learning::ObservationQuery& q) const override;
  void update(const learning::Window& w) override { inner_->update(w); }
  bool wants_updates() const override { return inner_->wants_updates(); }
  bool wants_landmark_covariances() const override { return inner_->wants_landmark_covariances(); }
  int alternations() const override { return inner_->alternations(); }
  /// The entries of frame t_ns (the last solve's, when tracking solved more than once); forgets older frames.
  std::vector<Entry> take(int64_t t_ns);

 private:
  std::unique_ptr<learning::UncertaintyLearner> inner_;
  mutable std::mutex m_;
  mutable std::vector<Entry> entries_;
};

}  // namespace sulvio::tools
