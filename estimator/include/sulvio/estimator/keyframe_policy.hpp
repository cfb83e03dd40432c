// When a frame becomes a keyframe: never before min_interval_s; after max_interval_s, unless the
// camera is still (a measured parallax below still_parallax_px), and after still_max_interval_s
// always; in between when the tracks moved enough since the last keyframe once the rotation is taken
// out (parallax, which is what triangulates new points and constrains depth), or when the map
// landmarks still seen fell below min_tracked_ratio of those seen at the last keyframe, or below
// min_tracked. An unknown parallax (NaN: too few common features) never counts as still.
#pragma once

#include <vector>

#include "sulvio/estimator/options.hpp"

namespace sulvio::estimator {

struct KeyframeDecision {
  bool make = false;
  const char* reason = "";  ///< "time", "parallax", "tracked-ratio", "few-tracked" or "" (no keyframe)
};

KeyframeDecision decide_keyframe(const KeyframeOptions& o, double since_keyframe_s, double parallax_px, int tracked_now,
                                 int tracked_at_keyframe);

/// Median rotation-compensated motion (px) of the features present both at the keyframe and now, in
/// cam0: the keyframe's bearing rotated into the current camera (R_cnow_ckf), projected with the
/// focal length focal_px on the normalized plane, against the current normalized coordinates.
/// Returns NaN with fewer than 5 common features.
double median_parallax_px(const std::vector<FeatureObservation>& keyframe, const std::vector<FeatureObservation>& now,
                          const Mat3& R_cnow_ckf, double focal_px);

}  // namespace sulvio::estimator
