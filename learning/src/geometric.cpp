#include "sulvio/learning/geometric.hpp"

namespace sulvio::learning {

PixelMapping read_pixel_mapping(LearnerOptions& o, double default_min_sigma_px) {
  PixelMapping m;
  m.lambda = o.number("lambda", 0.0, 0.0, 1e6);
  m.min_sigma_px = o.number("min_sigma_px", default_min_sigma_px, 1e-4, 1e3);
  m.max_sigma_px = o.number("max_sigma_px", 20.0, m.min_sigma_px, 1e4);
  return m;
}

GeometricLearner::GeometricLearner(LearnerOptions& o) : sigma_px_(o.number("sigma_px", 1.0, 1e-3, 1e3)), map_(read_pixel_mapping(o, 0.05)) {}

Mat2 GeometricLearner::information(const ObservationQuery& q) const {
  Mat3 sigma;
  Mat2 C;
  if (q.rig && triangulation_covariance_cached(q.landmark, *q.rig, sigma_px_, &sigma) && pixel_covariance(q.camera, q.T_w_c, q.landmark.p_w, sigma, &C))
    return information_from_covariance(C, map_);
  return Mat2::Identity() / (sigma_px_ * sigma_px_);
}

void GeometricLearner::landmark_information(const Landmark& lm, const Rig& rig, std::vector<Mat2>* out) const {
  out->assign(lm.observations.size(), Mat2::Identity() / (sigma_px_ * sigma_px_));
  ViewJacobians v;
  view_jacobians(lm, rig, &v);
  Mat3 sigma;
  std::vector<char> mapped(lm.observations.size(), 0);
  if (triangulation_covariance(v, sigma_px_, &sigma)) map_views(v, sigma, map_, out, &mapped);
}

}  // namespace sulvio::learning
