#include "sulvio/learning/learner.hpp"

namespace sulvio::learning {

void UncertaintyLearner::landmark_information(const Landmark& landmark, const Rig& rig, std::vector<Mat2>* out) const {
  out->resize(landmark.observations.size());
  for (std::size_t k = 0; k < landmark.observations.size(); ++k) {
    const Observation& ob = landmark.observations[k];
    (*out)[k] = information({landmark, ob, ob.T_w_c, *rig.camera[static_cast<std::size_t>(ob.camera)], &rig});
  }
}

}  // namespace sulvio::learning
