// Marginalization: the Schur complement of chosen variables out of the linearized factors that touch
// them, as a dense linear prior on the remaining variables (Sibley et al., "Sliding window filter
// with application to planetary landing", JFR 2010; Leutenegger et al., OKVIS, IJRR 2015, sec. 3.4).
//
// With the whitened Jacobians J = [J_m J_k] and residuals r of those factors at the linearization
// point x0 (m: marginalized, k: kept):
//   H = J'J, b = J'r,   H* = H_kk - H_km H_mm^-1 H_mk,   b* = b_k - H_km H_mm^-1 b_m
// The prior is kept in square-root form, which is better conditioned than storing H*: from the
// eigen-decomposition of the Jacobi-scaled D H* D = V diag(l) V' (D = diag(H*)^-1/2; eigenvalues
// below eps * l_max dropped, the rank is the residual dimension),
//   J* = diag(sqrt(l)) V' D^-1,  r0 = diag(1/sqrt(l)) V' D b*,  so 1/2 |r0 + J* d|^2 = 1/2 d'H*d + b*'d + c.
// First-estimate Jacobians: the prior stays linear in d = x (-) x0 about the recorded x0 (Log(x0^-1 x)
// for SE3, x - x0 for vectors), so J* never changes as the window slides; its Jacobian with respect
// to the solver's tangent is J* Jr^-1(d) for SE3 blocks (the derivative of the linear model itself).
// Robust losses of the marginalized factors are not applied (they are linearized as plain squares).
#pragma once

#include <memory>
#include <vector>

#include "sulvio/core/factor.hpp"

namespace sulvio {

/// A variable taking part in a marginalization: its value at the linearization point.
struct MarginalizationVariable {
  VarKind kind = VarKind::kVector;  ///< SE3 (7 ambient, 6 tangent) or R^n
  std::vector<double> x0;           ///< ambient value
  bool marginalize = false;
  int tangent_dim() const { return kind == VarKind::kSE3 ? 6 : static_cast<int>(x0.size()); }
};

/// A factor to fold in: its variables as indices into the variable list, and its sqrt-information
/// (empty = identity).
struct MarginalizationFactor {
  std::shared_ptr<const Factor> factor;
  std::vector<int> vars;
  Eigen::MatrixXd sqrt_info;
};

/// The dense linear prior on the kept variables (in the order they appear in the variable list).
class MarginalPrior final : public Factor {
 public:
  MarginalPrior(std::vector<MarginalizationVariable> kept, Eigen::MatrixXd J, Eigen::VectorXd r0);
  int residual_dim() const override { return static_cast<int>(r0_.size()); }
  int num_variables() const override { return static_cast<int>(kept_.size()); }
  int tangent_dim(int i) const override { return kept_[static_cast<std::size_t>(i)].tangent_dim(); }
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override;

  const Eigen::MatrixXd& jacobian() const { return J_; }
  /// The variables it is over, with their linearization point x0.
  const std::vector<MarginalizationVariable>& variables() const { return kept_; }
  const Eigen::VectorXd& r0() const { return r0_; }
  /// H* = J*'J* and b* = J*'r0, the information form.
  Eigen::MatrixXd information() const { return J_.transpose() * J_; }
  Eigen::VectorXd information_vector() const { return J_.transpose() * r0_; }

 private:
  std::vector<MarginalizationVariable> kept_;
  std::vector<int> offset_;
  Eigen::MatrixXd J_;
  Eigen::VectorXd r0_;
};

/// Linearize the factors at the variables' x0 and marginalize the flagged variables. Kept variables
/// without any information in the result are left out of the prior. Returns null if a factor fails to
/// evaluate or nothing is kept. kept_index (optional) receives, per variable of the prior, its index
/// in vars. eigen_threshold is relative to the largest eigenvalue after Jacobi scaling.
std::shared_ptr<MarginalPrior> marginalize(const std::vector<MarginalizationVariable>& vars,
                                           const std::vector<MarginalizationFactor>& factors,
                                           std::vector<int>* kept_index = nullptr, double eigen_threshold = 1e-12);

/// The same from an information form already linearized at the variables' x0: H = J'J and b = J'r
/// over the variables' tangents in list order (e.g. a sparse solver's normal equations with the
/// landmarks already Schur-complemented out). Returns null if nothing is kept.
std::shared_ptr<MarginalPrior> marginalize_information(const std::vector<MarginalizationVariable>& vars, const Eigen::MatrixXd& H,
                                                       const Eigen::VectorXd& b, std::vector<int>* kept_index = nullptr,
                                                       double eigen_threshold = 1e-12);

/// Whitened H = J'J and b = J'r of the factors at the variables' x0, in list order; ok is false if a
/// factor fails to evaluate.
void linearize_dense(const std::vector<MarginalizationVariable>& vars, const std::vector<MarginalizationFactor>& factors,
                     Eigen::MatrixXd* H, Eigen::VectorXd* b, bool* ok);

}  // namespace sulvio
