// A least-squares problem: factors over variables of a Values store, each with its own
// square-root information (whitening) and optional robust loss.
//
//   cost = 1/2 sum_f rho_f(|L_f r_f(x)|^2)      (rho = identity without a loss)
//
// A sliding window edits its problem between solves: factors are removed (outliers, marginalized
// states), replaced (a new marginal prior) and re-weighted (a learner's new information). Factor ids
// stay valid until their factor is removed; a removed id is recycled by a later add_factor.
// structure_version() changes with every edit that changes which variables a solve couples (adding
// or removing a factor, marking eliminations), not with a new sqrt-information or loss, so a Solver
// reuses its symbolic structure across re-weightings.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "sulvio/core/factor.hpp"
#include "sulvio/solver/loss.hpp"
#include "sulvio/solver/values.hpp"

namespace sulvio::solver {

using FactorId = int;

struct FactorEntry {
  std::shared_ptr<const Factor> factor;  ///< null once removed
  std::vector<VarId> vars;
  Eigen::MatrixXd sqrt_info;          ///< residual_dim x residual_dim, any square L (lower triangular from sqrt_information()); empty = identity
  std::shared_ptr<const Loss> loss;   ///< null = plain least squares
  bool active() const { return factor != nullptr; }
};

class Problem {
 public:
  /// Add a factor. Its variable count and tangent dimensions must match vars (contract check against
  /// the Values used to solve, at solve time). sqrt_info may be empty (identity).
  FactorId add_factor(std::shared_ptr<const Factor> factor, std::vector<VarId> vars, Eigen::MatrixXd sqrt_info = {},
                      std::shared_ptr<const Loss> loss = nullptr);
  /// Remove a factor; its id becomes free for reuse.
  void remove_factor(FactorId id);
  /// New whitening (and loss) for an existing factor; the structure is unchanged.
  /// Copies into the factor's storage (no allocation when the size is the same as before).
  void set_sqrt_info(FactorId id, const Eigen::Ref<const Eigen::MatrixXd>& sqrt_info);
  /// The same for many factors with residuals of one dimension: blocks holds ids.size() dim x dim
  /// matrices, column-major, one after another. Faster than one call each on a large problem.
  void set_sqrt_infos(std::span<const FactorId> ids, int dim, const double* blocks);
  void set_loss(FactorId id, std::shared_ptr<const Loss> loss);

  /// Mark a variable for elimination by the Schur complement (landmarks: points, inverse depths).
  /// Every factor may touch at most one eliminated variable; a variable that would break this is kept
  /// in the reduced system instead.
  void set_eliminate(VarId v, bool eliminate = true);
  bool eliminate(VarId v) const { return v < static_cast<VarId>(eliminate_.size()) && eliminate_[static_cast<std::size_t>(v)]; }

  /// All entries by id, removed ones included (active() false): skip those.
  const std::vector<FactorEntry>& factors() const { return factors_; }
  const FactorEntry& factor(FactorId id) const;
  /// Number of ids (active and removed).
  std::size_t num_factors() const { return factors_.size(); }
  std::size_t num_active() const { return factors_.size() - free_.size(); }
  std::uint64_t structure_version() const { return version_; }
  /// Changes with every set_sqrt_info() and set_loss().
  std::uint64_t weights_version() const { return weights_version_; }

 private:
  FactorEntry& entry(FactorId id);
  std::vector<FactorEntry> factors_;
  std::vector<FactorId> free_;
  std::vector<bool> eliminate_;
  std::uint64_t version_ = 0;
  std::uint64_t weights_version_ = 0;
};

}  // namespace sulvio::solver
