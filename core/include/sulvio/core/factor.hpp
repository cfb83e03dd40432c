// The abstract factor (residual) interface shared by the factors layer, which implements it, and the
// solver, which evaluates it. It lives in core so that neither of those two layers depends on the
// other: factors -> core <- solver.
//
// A factor maps its variables to an UNWHITENED residual r. The square-root information and the robust
// loss are not part of the factor: the solver applies them (whitening r_w = L r, then the loss), so a
// factor never knows where its weight came from (compare Ceres' CostFunction / LossFunction split and
// GTSAM's NoiseModelFactor / noiseModel).
//
// Parameters are passed as pointers to each variable's ambient storage:
//   R^n  : n doubles
//   SE3  : 7 doubles [qx qy qz qw tx ty tz] (Eigen quaternion coefficient order), see load_se3().
// Jacobians are taken with respect to each variable's TANGENT (right retraction, X (+) d = X Exp(d)
// for SE3, x + d for R^n), row-major residual_dim x tangent_dim, so the solver needs no separate
// manifold Jacobian.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>

#include "sulvio/core/se3.hpp"

namespace sulvio {

/// Ambient size of an SE3 variable in the solver's storage.
inline constexpr int kSE3AmbientDim = 7;

/// What a variable is: the solver stores and retracts it by kind, and a marginalization linearizes
/// it by kind.
enum class VarKind : std::uint8_t {
  kVector,  ///< R^n, retraction x + d
  kSE3,     ///< SE3 stored [qx qy qz qw tx ty tz], tangent [rho; theta], retraction T Exp(d)
};

inline SE3 load_se3(const double* p) {
  return SE3(Eigen::Quaterniond(p[3], p[0], p[1], p[2]), Vec3(p[4], p[5], p[6]));
}
inline void store_se3(const SE3& T, double* p) {
  const Eigen::Quaterniond& q = T.quaternion();
  p[0] = q.x(), p[1] = q.y(), p[2] = q.z(), p[3] = q.w();
  p[4] = T.translation().x(), p[5] = T.translation().y(), p[6] = T.translation().z();
}

class Factor {
 public:
  virtual ~Factor() = default;
  virtual int residual_dim() const = 0;
  virtual int num_variables() const = 0;
  /// Tangent dimension of variable slot i (3 for a point, 6 for SE3, ...).
  virtual int tangent_dim(int i) const = 0;
  /// residual: residual_dim doubles (output). jacobians: null, or one pointer per variable slot, each
  /// null (not needed, e.g. a constant variable) or residual_dim x tangent_dim(i) row-major (output).
  /// Returns false on numerical failure (a point behind the camera, ...): the solver rejects the step.
  /// Must be reentrant: the solver evaluates different factors (and the same one) from several threads.
  virtual bool evaluate(const double* const* params, double* residual, double* const* jacobians) const = 0;
};

/// A factor whose sizes are known at compile time: residual R, tangent dimensions D...
template <int R, int... D>
class SizedFactor : public Factor {
 public:
  static constexpr int kResidualDim = R;
  static constexpr int kNumVariables = sizeof...(D);
  static constexpr std::array<int, sizeof...(D)> kTangentDims = {D...};

  template <int I>
  using Jacobian = Eigen::Map<Eigen::Matrix<double, R, kTangentDims[I], (kTangentDims[I] > 1 ? Eigen::RowMajor : Eigen::ColMajor)>>;
  using Residual = Eigen::Map<Eigen::Matrix<double, R, 1>>;

  int residual_dim() const final { return R; }
  int num_variables() const final { return kNumVariables; }
  int tangent_dim(int i) const final { return kTangentDims[static_cast<std::size_t>(i)]; }
};

}  // namespace sulvio
