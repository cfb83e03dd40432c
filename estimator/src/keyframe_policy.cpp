#include "sulvio/estimator/keyframe_policy.hpp"

#include <algorithm>
#include <limits>
#include <unordered_map>

namespace sulvio::estimator {

KeyframeDecision decide_keyframe(const KeyframeOptions& o, double since_keyframe_s, double parallax_px, int tracked_now,
                                 int tracked_at_keyframe) {
  KeyframeDecision d;
  if (since_keyframe_s < o.min_interval_s) return d;
  d.make = true;
  // A parallax is measured (not NaN) and below the still threshold: the camera has not moved.
  const bool still = parallax_px < o.still_parallax_px;
  if (since_keyframe_s >= o.still_max_interval_s || (since_keyframe_s >= o.max_interval_s && !still)) {
    d.reason = "time";
  } else if (parallax_px >= o.min_parallax_px) {
    d.reason = "parallax";
  } else if (tracked_now < o.min_tracked) {
    d.reason = "few-tracked";
  } else if (tracked_at_keyframe > 0 && static_cast<double>(tracked_now) < o.min_tracked_ratio * tracked_at_keyframe) {
    d.reason = "tracked-ratio";
  } else {
    d.make = false;
  }
  return d;
}

double median_parallax_px(const std::vector<FeatureObservation>& keyframe, const std::vector<FeatureObservation>& now,
                          const Mat3& R_cnow_ckf, double focal_px) {
  std::unordered_map<std::uint64_t, const FeatureObservation*> at_kf;
  for (const auto& f : keyframe) at_kf.emplace(f.id, &f);
  std::vector<double> d;
  for (const auto& f : now) {
    const auto it = at_kf.find(f.id);
    if (it == at_kf.end()) continue;
    const Vec3 r = R_cnow_ckf * Vec3(it->second->xy0.x(), it->second->xy0.y(), 1.0);
    if (r.z() <= 1e-6) continue;
    d.push_back(focal_px * (r.head<2>() / r.z() - f.xy0).norm());
  }
  if (d.size() < 5) return std::numeric_limits<double>::quiet_NaN();
  const auto mid = d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2);
  std::nth_element(d.begin(), mid, d.end());
  return *mid;
}

}  // namespace sulvio::estimator
