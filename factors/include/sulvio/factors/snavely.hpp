// BAL (Snavely) camera reprojection factor, for the solver benchmark on "Bundle Adjustment in the
// Large" problems (Agarwal et al., ECCV 2010; model of Snavely, Seitz, Szeliski, "Photo Tourism", 2006).
//
// Variables: camera c = [w (angle-axis, 3), t (3), f, k1, k2] in R^9 (Euclidean, as Ceres'
// bundle_adjuster), point X in R^3.
//   P = R(w) X + t,  p = -P.xy / P.z,  d = 1 + k1 |p|^2 + k2 |p|^4,  r = f d p - uv_observed.
// Jacobians (analytic):
//   dP/dw = -R [X]x Jr(w) = -[R X]x Jl(w)   (R(w + e) = R(w) Exp(Jr(w) e) + O(e^2), R Jr = Jl)
//   dP/dt = I,  dP/dX = R
//   dp/dP = [-1/z 0 Px/z^2; 0 -1/z Py/z^2]
//   dr/dp = f (d I + 2 (k1 + 2 k2 |p|^2) p p^T),  dr/df = d p,  dr/dk1 = f |p|^2 p,  dr/dk2 = f |p|^4 p
// A point on the camera plane (|P.z| < 1e-12) returns false.
#pragma once

#include "sulvio/core/factor.hpp"

namespace sulvio {

class SnavelyFactor final : public SizedFactor<2, 9, 3> {
 public:
  explicit SnavelyFactor(const Eigen::Vector2d& uv) : uv_(uv) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override;

  /// The same model as a free function, for tests and the Ceres counterparts.
  static bool project(const double* camera, const double* point, Eigen::Vector2d* uv);

 private:
  Eigen::Vector2d uv_;
};

}  // namespace sulvio
