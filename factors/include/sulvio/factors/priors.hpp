// Gaussian priors on one variable: the gauge priors of the first keyframe, the tracking prior on the
// predicted pose. The information is passed to the solver beside the factor, never stored in it.
#pragma once

#include "sulvio/core/factor.hpp"
#include "sulvio/core/se3.hpp"

namespace sulvio {

/// Gaussian prior on an SE3 variable: r = Log(T0^-1 T), d r / d T = Jr^-1(r).
class Se3PriorFactor final : public SizedFactor<6, 6> {
 public:
  explicit Se3PriorFactor(const SE3& T0) : T0_(T0) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override;
  const SE3& mean() const { return T0_; }

 private:
  SE3 T0_;
};

/// Gaussian prior on an R^N variable: r = x - x0.
template <int N>
class VectorPriorFactor final : public SizedFactor<N, N> {
 public:
  explicit VectorPriorFactor(const Eigen::Matrix<double, N, 1>& x0) : x0_(x0) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override {
    typename SizedFactor<N, N>::Residual r(residual);
    r = Eigen::Map<const Eigen::Matrix<double, N, 1>>(params[0]) - x0_;
    if (jacobians && jacobians[0]) {
      typename SizedFactor<N, N>::template Jacobian<0> J(jacobians[0]);
      J.setIdentity();
    }
    return true;
  }
  const Eigen::Matrix<double, N, 1>& mean() const { return x0_; }

 private:
  Eigen::Matrix<double, N, 1> x0_;
};

}  // namespace sulvio
