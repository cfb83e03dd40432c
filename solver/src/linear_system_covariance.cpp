// LinearSystem: covariances from the factorization (one variable, jointly several, the reduced
// normal equations for the marginalization).
#include "linear_system.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>

#include "cholmod_backend.hpp"
#include "linear_system_detail.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::solver {
using namespace detail;

bool LinearSystem::factorize_undamped() {
  Eigen::VectorXd delta;
  double mc;
  return solve(0.0, &delta, &mc, nullptr, /*skip_degenerate_landmarks=*/true) == SolveStatus::kOk;
}

int LinearSystem::degenerate_landmarks() const {
  int n = 0;
  for (char ok : landmark_ok_) n += !ok;
  return n;
}

int LinearSystem::reduced_block_of_var(VarId v) const {
  if (v < 0 || v >= static_cast<VarId>(var_col_.size()) || var_col_[static_cast<std::size_t>(v)] < 0 ||
      var_elim_[static_cast<std::size_t>(v)] >= 0)
    return -1;
  const auto it = std::lower_bound(reduced_var_.begin(), reduced_var_.end(), v);
  return it != reduced_var_.end() && *it == v ? static_cast<int>(it - reduced_var_.begin()) : -1;
}

bool LinearSystem::joint_covariance_from_factorization(const std::vector<VarId>& vars, Eigen::MatrixXd* cov) {
  if (!factorized_ || !undamped_) return false;
  std::vector<int> blocks;
  int n = 0;
  for (VarId v : vars) {
    const int a = reduced_block_of_var(v);
    if (a < 0) return false;
    blocks.push_back(a);
    n += reduced_dim_[static_cast<std::size_t>(a)];
  }
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(nr_, n);
  int c = 0;
  for (int a : blocks) {
    for (int i = 0; i < reduced_dim_[static_cast<std::size_t>(a)]; ++i) B(reduced_offset_[static_cast<std::size_t>(a)] + i, c + i) = 1.0;
    c += reduced_dim_[static_cast<std::size_t>(a)];
  }
  if (!solve_reduced(&B)) return false;
  // Rows of the selected blocks, then undo the Jacobi scale on both sides.
  Eigen::VectorXd s(n);
  Eigen::MatrixXd C(n, n);
  int r = 0;
  for (int a : blocks) {
    const int da = reduced_dim_[static_cast<std::size_t>(a)], off = reduced_offset_[static_cast<std::size_t>(a)];
    C.middleRows(r, da) = B.middleRows(off, da);
    s.segment(r, da) = Eigen::Map<const Eigen::VectorXd>(scale_.data() + off, da);
    r += da;
  }
  *cov = s.asDiagonal() * C * s.asDiagonal();
  *cov = 0.5 * (*cov + cov->transpose());
  return cov->allFinite();
}

bool LinearSystem::reduced_normal_equations(std::vector<VarId>* order, Eigen::MatrixXd* H, Eigen::VectorXd* b) {
  // The undamped Schur complement, assembled densely; factorizing it is not required (it may well
  // be singular, e.g. before a marginalization fixes the gauge), so S and g are taken before that.
  Eigen::VectorXd delta;
  double mc;
  capture_reduced_ = true;
  (void)solve(0.0, &delta, &mc, nullptr, /*skip_degenerate_landmarks=*/true);
  capture_reduced_ = false;
  order->assign(reduced_var_.begin(), reduced_var_.end());
  *H = schur_S_;
  *b = schur_g_;
  const Eigen::Map<const Eigen::VectorXd> s(scale_.data(), nr_);
  const Eigen::VectorXd si = s.cwiseInverse();
  *H = si.asDiagonal() * (*H) * si.asDiagonal();
  *b = si.asDiagonal() * (*b);
  return H->allFinite() && b->allFinite();
}

bool LinearSystem::marginal_covariance(VarId v, Eigen::MatrixXd* cov) {
  return factorize_undamped() && covariance_from_factorization(v, cov);
}

bool LinearSystem::covariance_from_factorization(VarId v, Eigen::MatrixXd* cov) {
  if (v < 0 || v >= static_cast<VarId>(var_col_.size()) || var_col_[static_cast<std::size_t>(v)] < 0) return false;
  if (!factorized_ || !undamped_) return false;
  const int p = var_elim_[static_cast<std::size_t>(v)];
  if (p < 0) {
    const int c = var_col_[static_cast<std::size_t>(v)];
    int d = 0;
    for (std::size_t a = 0; a < reduced_var_.size(); ++a)
      if (reduced_var_[a] == v) d = reduced_dim_[a];
    Eigen::MatrixXd B = Eigen::MatrixXd::Zero(nr_, d);
    for (int i = 0; i < d; ++i) B(c + i, i) = 1.0;
    if (!solve_reduced(&B)) return false;
    const Eigen::Map<const Eigen::VectorXd> s(scale_.data() + c, d);
    *cov = s.asDiagonal() * B.middleRows(c, d) * s.asDiagonal();
    return cov->allFinite();
  }
  // Landmark: Sigma = Vinv + Z S^-1 Z',  Z = Vinv W_p  (dp x Nr, nonzero on the blocks it sees).
  if (!landmark_ok_[static_cast<std::size_t>(p)]) return false;
  const Landmark& lm = elim_[static_cast<std::size_t>(p)];
  const int dp = lm.dim;
  const Eigen::Map<const Eigen::MatrixXd> Vi(vinv_.data() + vinv_off_[static_cast<std::size_t>(p)], dp, dp);
  Eigen::MatrixXd Zt = Eigen::MatrixXd::Zero(nr_, dp);
  int woff = 0;
  for (int a : lm.reduced_blocks) {
    const int da = reduced_dim_[static_cast<std::size_t>(a)];
    Zt.middleRows(reduced_offset_[static_cast<std::size_t>(a)], da) =
        Eigen::Map<const Eigen::MatrixXd>(landmark_w_.data() + lm.w_offset + woff, da, dp) * Vi;
    woff += dp * da;
  }
  Eigen::MatrixXd X = Zt;
  if (!solve_reduced(&X)) return false;
  const Eigen::Map<const Eigen::VectorXd> s(scale_.data() + lm.col, dp);
  *cov = s.asDiagonal() * (Vi + Zt.transpose() * X) * s.asDiagonal();
  return cov->allFinite();
}

}  // namespace sulvio::solver
