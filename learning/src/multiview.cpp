#include "sulvio/learning/multiview.hpp"

#include <algorithm>

#include "sulvio/learning/geometric.hpp"

namespace sulvio::learning {

MultiviewLearner::MultiviewLearner(LearnerOptions& o)
    : min_observations_(o.integer("min_observations", 3, 2, 1000)),
      alternations_(o.integer("alternations", 1, 1, 10)),
      diagonal_(o.choice("covariance", "full", {"full", "diagonal"}) == "diagonal"),
      fallback_geometric_(o.choice("fallback", "geometric", {"geometric", "uniform"}) == "geometric"),
      sigma_px_(o.number("sigma_px", 1.0, 1e-3, 1e3)),
      map_(read_pixel_mapping(o, 0.2)) {}

const Mat3* MultiviewLearner::covariance(std::uint64_t id) const {
  const auto it = sigma_.find(id);
  return it == sigma_.end() ? nullptr : &it->second;
}

Mat2 MultiviewLearner::information(const ObservationQuery& q) const {
  Mat2 C;
  if (const Mat3* s = covariance(q.landmark.id); s && pixel_covariance(q.camera, q.T_w_c, q.landmark.p_w, *s, &C))
    return information_from_covariance(C, map_);
  Mat3 sigma;
  if (fallback_geometric_ && q.rig && triangulation_covariance_cached(q.landmark, *q.rig, sigma_px_, &sigma) &&
      pixel_covariance(q.camera, q.T_w_c, q.landmark.p_w, sigma, &C))
    return information_from_covariance(C, map_);
  return Mat2::Identity() / (sigma_px_ * sigma_px_);
}

void MultiviewLearner::landmark_information(const Landmark& lm, const Rig& rig, std::vector<Mat2>* out) const {
  const std::size_t n = lm.observations.size();
  out->assign(n, Mat2::Identity() / (sigma_px_ * sigma_px_));
  ViewJacobians v;
  view_jacobians(lm, rig, &v);
  std::vector<char> mapped(n, 0);
  if (const Mat3* s = covariance(lm.id)) map_views(v, *s, map_, out, &mapped);
  // Views the learned covariance did not map (none learned, or not finite) fall back, as in information().
  if (!fallback_geometric_ || std::count(mapped.begin(), mapped.end(), 1) == v.usable) return;
  Mat3 sigma;
  if (triangulation_covariance(v, sigma_px_, &sigma)) map_views(v, sigma, map_, out, &mapped);
}

void MultiviewLearner::update(const Window& w) {
  sigma_.clear();
  for (const Landmark& lm : w.landmarks) {
    Mat3 s;
    if (multiview_covariance(lm, min_observations_, diagonal_, &s)) sigma_.emplace(lm.id, s);
  }
}

}  // namespace sulvio::learning
