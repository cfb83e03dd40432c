// The store of optimization state: typed variable blocks in one contiguous buffer. It is the only
// place that holds state; the solver updates it in place and callers read results from it.
//
// Variables can be removed (a sliding window drops marginalized keyframes and lost landmarks). A removed
// id is recycled by a later add of the same ambient size, so the buffer does not grow as a window
// slides; ids of live variables never change. structure_version() changes whenever the set of
// variables or their constant flags change, so that a Solver can tell when its structure is stale.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "sulvio/core/factor.hpp"
#include "sulvio/core/se3.hpp"

namespace sulvio::solver {

using VarId = int;

using sulvio::VarKind;  // core/factor.hpp

class Values {
 public:
  VarId add_vector(const Eigen::VectorXd& x);
  VarId add_vector(const double* x, int n);
  VarId add_se3(const SE3& T);

  /// Remove a variable: its id is dead until an add recycles it. No factor may refer to it at the next
  /// solve (contract check there).
  void remove(VarId v);
  bool is_removed(VarId v) const { return vars_[check(v)].removed; }

  /// Number of ids (live and removed): every id in [0, size()) is valid to ask is_removed().
  int size() const { return static_cast<int>(vars_.size()); }
  int num_live() const { return size() - static_cast<int>(free_.size()); }
  /// Changes whenever a variable is added, removed, or its constant flag changes.
  std::uint64_t structure_version() const { return version_; }
  VarKind kind(VarId v) const { return vars_[check(v)].kind; }
  int ambient_dim(VarId v) const { return vars_[check(v)].ambient; }
  int tangent_dim(VarId v) const { return vars_[check(v)].tangent; }

  /// A constant block keeps its value; factors still read it.
  void set_constant(VarId v, bool constant = true) {
    Var& x = vars_[check(v)];
    if (x.constant != constant) ++version_;
    x.constant = constant;
  }
  bool is_constant(VarId v) const { return vars_[check(v)].constant; }

  const double* data(VarId v) const { return data_.data() + vars_[check(v)].offset; }
  /// Write access (set_se3, retract and the mutable vector() go through it): counts as a change of
  /// the values, whether or not it writes.
  double* data(VarId v) {
    ++data_version_;
    return data_.data() + vars_[check(v)].offset;
  }
  /// Changes with every write access to the values (and every set_raw): a Solver hands out its last
  /// linearization only while this is what it was at that linearization.
  std::uint64_t data_version() const { return data_version_; }

  SE3 se3(VarId v) const;
  void set_se3(VarId v, const SE3& T);
  Eigen::Map<const Eigen::VectorXd> vector(VarId v) const;
  Eigen::Map<Eigen::VectorXd> vector(VarId v);

  /// x <- x (+) delta (delta has tangent_dim(v) entries).
  void retract(VarId v, const double* delta);
  /// Euclidean norm of the whole ambient buffer (for parameter tolerances).
  double ambient_norm() const;
  /// Copy of the ambient buffer / restore from one (step rejection).
  const std::vector<double>& raw() const { return data_; }
  void set_raw(const std::vector<double>& d);

 private:
  struct Var {
    std::int64_t offset;
    int ambient, tangent;
    VarKind kind;
    bool constant = false;
    bool removed = false;
  };
  std::size_t check(VarId v) const;
  /// A free id of this ambient size (removed earlier), or -1.
  VarId take_free(int ambient);
  std::vector<Var> vars_;
  std::vector<double> data_;
  std::vector<VarId> free_;
  std::uint64_t version_ = 0;
  std::uint64_t data_version_ = 0;
};

}  // namespace sulvio::solver
