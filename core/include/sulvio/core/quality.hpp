// Per-observation quality signals: what the image frontend measured about each feature, for the
// uncertainty learners (learning/) to weight observations by. They live in core because both the
// frontend, which computes them, and the learners, which read them, depend on core only.
#pragma once

#include <array>
#include <limits>

namespace sulvio {

/// Quality signals of one observation. To add one: a new enumerator before kCount, its name in
/// quality_signal_name(), and its computation in the frontend (one place, frontend/src/stereo_frontend.cpp).
/// Learners read them by enumerator; absent values (no stereo match) are NaN.
enum class QualitySignal : int {
  kDetectorScore = 0,     ///< Shi-Tomasi min eigenvalue at detection (image gradients in DN/px, 7x7 window, mean)
  kKltResidual,           ///< mean absolute patch difference of the temporal KLT, DN (0 at detection)
  kForwardBackwardError,  ///< px, temporal KLT tracked back to the previous frame (0 at detection)
  kPyramidLevel,          ///< pyramid level with the strongest scale-normalized corner response at detection
  kStereoEpipolarError,   ///< px in cam1 (distance to the epipolar line of the cam0 point); NaN without a match
  kGradientStrength,      ///< mean gradient magnitude in a 7x7 window at the current position, DN/px
  kTrackAge,              ///< frames since detection (0: detected in this frame)
  kCount
};
inline constexpr int kQualitySignalCount = static_cast<int>(QualitySignal::kCount);
const char* quality_signal_name(QualitySignal s);

struct QualitySignals {
  std::array<double, kQualitySignalCount> values;
  QualitySignals() { values.fill(std::numeric_limits<double>::quiet_NaN()); }
  double operator[](QualitySignal s) const { return values[static_cast<std::size_t>(s)]; }
  double& operator[](QualitySignal s) { return values[static_cast<std::size_t>(s)]; }
};

}  // namespace sulvio
