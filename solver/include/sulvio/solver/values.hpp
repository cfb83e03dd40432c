// The store of optimization state: typed variable blocks in one contiguous buffer. It is the only
// place that holds state; the solver updates it in place and callers read results from it.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "sulvio/core/factor.hpp"
#include "sulvio/core/se3.hpp"

namespace sulvio::solver {

using VarId = int;

enum class VarKind : std::uint8_t {
  kVector,  ///< R^n, retraction x + d
  kSE3,     ///< SE3 stored [qx qy qz qw tx ty tz], tangent [rho; theta], retraction T Exp(d)
};

class Values {
 public:
  VarId add_vector(const Eigen::VectorXd& x);
  VarId add_vector(const double* x, int n);
  VarId add_se3(const SE3& T);

  int size() const { return static_cast<int>(vars_.size()); }
  VarKind kind(VarId v) const { return vars_[check(v)].kind; }
  int ambient_dim(VarId v) const { return vars_[check(v)].ambient; }
  int tangent_dim(VarId v) const { return vars_[check(v)].tangent; }

  /// A constant block keeps its value; factors still read it.
  void set_constant(VarId v, bool constant = true) { vars_[check(v)].constant = constant; }
  bool is_constant(VarId v) const { return vars_[check(v)].constant; }

  const double* data(VarId v) const { return data_.data() + vars_[check(v)].offset; }
  double* data(VarId v) { return data_.data() + vars_[check(v)].offset; }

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
  };
  std::size_t check(VarId v) const;
  std::vector<Var> vars_;
  std::vector<double> data_;
};

}  // namespace sulvio::solver
