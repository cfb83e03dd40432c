// A least-squares problem: factors over variables of a Values store, each with its own
// square-root information (whitening) and optional robust loss.
//
//   cost = 1/2 sum_f rho_f(|L_f r_f(x)|^2)      (rho = identity without a loss)
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "sulvio/core/factor.hpp"
#include "sulvio/solver/loss.hpp"
#include "sulvio/solver/values.hpp"

namespace sulvio::solver {

struct FactorEntry {
  std::shared_ptr<const Factor> factor;
  std::vector<VarId> vars;
  Eigen::MatrixXd sqrt_info;          ///< residual_dim x residual_dim, upper triangular or full; empty = identity
  std::shared_ptr<const Loss> loss;   ///< null = plain least squares
};

class Problem {
 public:
  /// Add a factor. Its variable count and tangent dimensions must match vars (contract check against
  /// the Values used to solve, at solve time). sqrt_info may be empty (identity).
  int add_factor(std::shared_ptr<const Factor> factor, std::vector<VarId> vars, Eigen::MatrixXd sqrt_info = {},
                 std::shared_ptr<const Loss> loss = nullptr);

  /// Mark a variable for elimination by the Schur complement (landmarks: points, inverse depths).
  /// Every factor may touch at most one eliminated variable; a variable that would break this is kept
  /// in the reduced system instead.
  void set_eliminate(VarId v, bool eliminate = true);
  bool eliminate(VarId v) const { return v < static_cast<VarId>(eliminate_.size()) && eliminate_[static_cast<std::size_t>(v)]; }

  const std::vector<FactorEntry>& factors() const { return factors_; }
  std::size_t num_factors() const { return factors_.size(); }

 private:
  std::vector<FactorEntry> factors_;
  std::vector<bool> eliminate_;
};

}  // namespace sulvio::solver
