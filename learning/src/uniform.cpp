#include "sulvio/learning/uniform.hpp"

namespace sulvio::learning {

UniformLearner::UniformLearner(LearnerOptions& options) : sigma_px_(options.number("sigma_px", 1.0, 1e-3, 1e3)) {
  info_ = Mat2::Identity() / (sigma_px_ * sigma_px_);
}

}  // namespace sulvio::learning
