#include "sulvio/factors/priors.hpp"

namespace sulvio {

bool Se3PriorFactor::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  Mat6 J;
  Residual r(residual);
  r = load_se3(params[0]).minus(T0_, jacobians && jacobians[0] ? &J : nullptr);
  if (jacobians && jacobians[0]) {
    Jacobian<0> Jm(jacobians[0]);
    Jm = J;
  }
  return true;
}

}  // namespace sulvio
