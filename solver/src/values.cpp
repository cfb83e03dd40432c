#include "sulvio/solver/values.hpp"

#include <cmath>

#include "sulvio/core/assert.hpp"

namespace sulvio::solver {

std::size_t Values::check(VarId v) const {
  SULVIO_ASSERT(v >= 0 && v < static_cast<VarId>(vars_.size()), "unknown variable id");
  return static_cast<std::size_t>(v);
}

VarId Values::take_free(int ambient) {
  for (std::size_t k = 0; k < free_.size(); ++k) {
    const VarId v = free_[k];
    if (vars_[static_cast<std::size_t>(v)].ambient != ambient) continue;
    free_.erase(free_.begin() + static_cast<std::ptrdiff_t>(k));
    return v;
  }
  return -1;
}

VarId Values::add_vector(const double* x, int n) {
  SULVIO_ASSERT(n > 0, "a vector variable needs at least one entry");
  ++version_;
  if (const VarId v = take_free(n); v >= 0) {
    vars_[static_cast<std::size_t>(v)] = {vars_[static_cast<std::size_t>(v)].offset, n, n, VarKind::kVector, false, false};
    std::copy(x, x + n, data_.data() + vars_[static_cast<std::size_t>(v)].offset);
    return v;
  }
  vars_.push_back({static_cast<std::int64_t>(data_.size()), n, n, VarKind::kVector, false, false});
  data_.insert(data_.end(), x, x + n);
  return static_cast<VarId>(vars_.size() - 1);
}

VarId Values::add_vector(const Eigen::VectorXd& x) { return add_vector(x.data(), static_cast<int>(x.size())); }

VarId Values::add_se3(const SE3& T) {
  ++version_;
  if (const VarId v = take_free(kSE3AmbientDim); v >= 0) {
    vars_[static_cast<std::size_t>(v)] = {vars_[static_cast<std::size_t>(v)].offset, kSE3AmbientDim, 6, VarKind::kSE3, false, false};
    store_se3(T, data_.data() + vars_[static_cast<std::size_t>(v)].offset);
    return v;
  }
  vars_.push_back({static_cast<std::int64_t>(data_.size()), kSE3AmbientDim, 6, VarKind::kSE3, false, false});
  data_.resize(data_.size() + kSE3AmbientDim);
  store_se3(T, data_.data() + vars_.back().offset);
  return static_cast<VarId>(vars_.size() - 1);
}

void Values::remove(VarId v) {
  Var& x = vars_[check(v)];
  SULVIO_ASSERT(!x.removed, "variable removed twice");
  x.removed = true;
  x.constant = false;
  free_.push_back(v);
  ++version_;
}

SE3 Values::se3(VarId v) const {
  SULVIO_ASSERT(kind(v) == VarKind::kSE3, "variable is not an SE3");
  return load_se3(data(v));
}

void Values::set_se3(VarId v, const SE3& T) {
  SULVIO_ASSERT(kind(v) == VarKind::kSE3, "variable is not an SE3");
  store_se3(T, data(v));
}

Eigen::Map<const Eigen::VectorXd> Values::vector(VarId v) const {
  SULVIO_ASSERT(kind(v) == VarKind::kVector, "variable is not a vector");
  return {data(v), ambient_dim(v)};
}

Eigen::Map<Eigen::VectorXd> Values::vector(VarId v) {
  SULVIO_ASSERT(kind(v) == VarKind::kVector, "variable is not a vector");
  return {data(v), ambient_dim(v)};
}

void Values::retract(VarId v, const double* delta) {
  double* x = data(v);
  if (kind(v) == VarKind::kVector) {
    for (int i = 0; i < ambient_dim(v); ++i) x[i] += delta[i];
    return;
  }
  Vec6 d;
  for (int i = 0; i < 6; ++i) d[i] = delta[i];
  store_se3(load_se3(x).plus(d), x);
}

double Values::ambient_norm() const {
  double s = 0.0;
  for (double x : data_) s += x * x;
  return std::sqrt(s);
}

void Values::set_raw(const std::vector<double>& d) {
  SULVIO_ASSERT(d.size() == data_.size(), "raw buffer size mismatch");
  data_ = d;
  ++data_version_;
}

}  // namespace sulvio::solver
