#include "sulvio/core/quality.hpp"

#include "sulvio/core/assert.hpp"

namespace sulvio {

const char* quality_signal_name(QualitySignal s) {
  static const char* names[kQualitySignalCount] = {"detector_score",         "klt_residual",      "forward_backward_error_px",
                                                   "pyramid_level",          "stereo_epipolar_error_px", "gradient_strength",
                                                   "track_age"};
  const int i = static_cast<int>(s);
  SULVIO_ASSERT(i >= 0 && i < kQualitySignalCount, "no such quality signal");
  return names[i];
}

}  // namespace sulvio
