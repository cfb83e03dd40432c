#include "sulvio/learner_truth.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace sulvio::tools {

const SimulatedTruth::Point* SimulatedTruth::point(const learning::Landmark& lm) const {
  {
    std::lock_guard<std::mutex> lk(m_);
    if (const auto it = points_.find(lm.id); it != points_.end()) return &it->second;
  }
  if (lm.observations.empty()) return nullptr;
  const learning::Observation& first = lm.observations.front();
  Point p{sim_->feature_point(first.camera, first.t_ns, first.uv), first.t_ns, first.camera};
  std::lock_guard<std::mutex> lk(m_);
  return &points_.emplace(lm.id, p).first->second;  // unordered_map: references stay valid
}

std::optional<Vec3> SimulatedTruth::true_point(const learning::Landmark& lm) const {
  const Point* p = point(lm);
  return p ? p->p_w : std::nullopt;
}

bool SimulatedTruth::is_reference(const learning::Landmark& lm, const learning::Observation& ob) const {
  const Point* p = point(lm);
  return p && p->t_ns == ob.t_ns && p->camera == ob.camera;
}

std::optional<Vec2> SimulatedTruth::true_pixel(const learning::Landmark& lm, const learning::Observation& ob) const {
  const std::optional<Vec3> p = true_point(lm);
  if (!p) return std::nullopt;
  return sim_->project(ob.camera, ob.t_ns, *p, false);
}

double CalibrationStats::median_nees() const {
  if (nees.empty()) return std::nan("");
  std::vector<float> v = nees;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

void CalibrationStats::add(double nees_value, double bound95, double true_var, double claimed_var) {
  ++count;
  nees.push_back(static_cast<float>(nees_value));
  nees_sum += nees_value;
  within95 += nees_value <= bound95;
  true_var_sum += true_var;
  claimed_var_sum += claimed_var;
}

CalibrationRecorder::CalibrationRecorder(std::unique_ptr<learning::UncertaintyLearner> inner, std::shared_ptr<const SimulatedTruth> truth)
    : inner_(std::move(inner)), truth_(std::move(truth)) {}

bool is_window_query(const learning::ObservationQuery& q) {
  const auto& obs = q.landmark.observations;
  return !obs.empty() && &q.observation >= obs.data() && &q.observation < obs.data() + obs.size();
}

learning::Mat2 EllipseTap::information(const learning::ObservationQuery& q) const {
  const learning::Mat2 omega = inner_->information(q);
  if (q.observation.camera == 0 && !is_window_query(q)) {
    std::lock_guard<std::mutex> lk(m_);
    entries_.push_back({q.observation.t_ns, q.observation.uv, omega});
  }
  return omega;
}

std::vector<EllipseTap::Entry> EllipseTap::take(int64_t t_ns) {
  std::lock_guard<std::mutex> lk(m_);
  std::vector<Entry> out;
  // Tracking may solve a frame more than once (gating rounds, a RANSAC fallback): keep the last
  // round's entry per pixel.
  for (auto it = entries_.rbegin(); it != entries_.rend(); ++it) {
    if (it->t_ns != t_ns) continue;
    bool seen = false;
    for (const Entry& e : out) seen |= (e.uv - it->uv).squaredNorm() < 1e-12;
    if (!seen) out.push_back(*it);
  }
  entries_.clear();
  return out;
}

learning::Mat2 CalibrationRecorder::information(const learning::ObservationQuery& q) const {
  const learning::Mat2 omega = inner_->information(q);
  constexpr double kChi2_2_95 = 5.991;
  const auto p = truth_->true_pixel(q.landmark, q.observation);
  // A window query weights one of the landmark's own observations; tracking weights a new frame's.
  const bool in_window = is_window_query(q);
  // The observation that defines the landmark's true point has no error by construction.
  if (truth_->is_reference(q.landmark, q.observation)) return omega;
  std::lock_guard<std::mutex> lk(m_);
  if (!p) {
    ++r_.no_truth;
    return omega;
  }
  const Vec2 e = q.observation.uv - *p;
  const Eigen::LLT<learning::Mat2> llt(omega);
  const double claimed = 0.5 * llt.solve(learning::Mat2::Identity()).trace();
  const double nees = e.dot(omega * e), true_var = 0.5 * e.squaredNorm();
  (in_window ? r_.window : r_.tracking).add(nees, kChi2_2_95, true_var, claimed);
  if (in_window) {
    std::size_t b = 0;
    while (b + 1 < kSigmaEdges.size() && !(std::sqrt(claimed) <= kSigmaEdges[b])) ++b;
    r_.window_by_sigma[b].add(nees, kChi2_2_95, true_var, claimed);
  }
  return omega;
}

void CalibrationRecorder::update(const learning::Window& w) {
  if (inner_->wants_updates()) inner_->update(w);
  if (w.keyframes.empty()) return;
  // The estimate's world frame is not the simulator's: align the window by its newest keyframe.
  const sim::Simulation& sim = truth_->simulation();
  const learning::WindowKeyframe& newest = w.keyframes.back();
  const SE3 align = sim.T_w_b(newest.t_ns) * newest.T_w_b.inverse();
  const Mat3 R = align.rotation_matrix();
  constexpr double kChi2_3_95 = 7.815;
  for (const learning::Landmark& lm : w.landmarks) {
    if (!lm.has_covariance) continue;
    const auto p = truth_->true_point(lm);
    if (!p) continue;
    const Vec3 e = align * lm.p_w - *p;
    const Mat3 C = R * lm.covariance_w * R.transpose();
    const Eigen::LDLT<Mat3> ldlt(C);
    if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) continue;
    std::lock_guard<std::mutex> lk(m_);
    r_.landmarks.add(e.dot(ldlt.solve(e)), kChi2_3_95, e.squaredNorm() / 3.0, C.trace() / 3.0);
  }
}

CalibrationRecorder::Result CalibrationRecorder::result() const {
  std::lock_guard<std::mutex> lk(m_);
  return r_;
}

}  // namespace sulvio::tools
