// Internal to the solver: what the parts of LinearSystem share (structure analysis in
// linear_system_structure.cpp, the Schur kernels in linear_system_schur.cpp, evaluation and the
// solve in linear_system.cpp, covariances in linear_system_covariance.cpp).
#pragma once

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>
#include <Eigen/Core>
#include <chrono>

namespace sulvio::solver::detail {


using Clock = std::chrono::steady_clock;
inline double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// Storage order of a fixed R x C block stored row-major: a single column must be ColMajor for Eigen.
template <int R, int C>
constexpr int row_major_order() {
  return (C == 1 && R != 1) ? Eigen::ColMajor : Eigen::RowMajor;
}
template <int R, int C>
using ConstRowMap = Eigen::Map<const Eigen::Matrix<double, R, C, row_major_order<R, C>()>>;
template <int R, int C>
using StridedBlock = Eigen::Map<Eigen::Matrix<double, R, C>, 0, Eigen::OuterStride<>>;

// Kernel ids for landmarks whose factors all have the same sizes (residual, landmark, reduced block).
enum Kernel { kGeneric = 0, kR2P3A9 = 1, kR2P3A6 = 2, kR2P1A6 = 3, kR4P3A6 = 4 };
inline int kernel_for(int r, int dp, int da) {
  if (r == 2 && dp == 3 && da == 9) return kR2P3A9;
  if (r == 2 && dp == 3 && da == 6) return kR2P3A6;
  if (r == 2 && dp == 1 && da == 6) return kR2P1A6;
  if (r == 4 && dp == 3 && da == 6) return kR4P3A6;
  return kGeneric;
}

// Variables per factor. A marginal prior over a window of N keyframes with pose, velocity and bias
// as separate variables touches up to 3 (N - 1); 128 covers windows of 40 keyframes.
constexpr int kMaxSlots = 128;

/// A landmark block is singular in all but round-off when a squared Cholesky pivot falls below
/// 1e-12 of the largest diagonal entry (a point seen once has an exactly rank-2 block; rounding
/// leaves a pivot of ~1e-16 relative). A far point seen over a small baseline stays far above this.
template <typename L, typename M>
bool pivots_ok(const L& llt_matrix, const M& V) {
  const double max_diag = V.diagonal().cwiseAbs().maxCoeff();
  return llt_matrix.diagonal().cwiseAbs2().minCoeff() > 1e-12 * max_diag;
}

/// V^-1 of a landmark's (damped) block by Cholesky, stored with E'r for the back-substitution.
/// False if V is not positive definite.
/// Rows of an accumulation block of S whose row block has dimension da: blocks of 6 rows (poses,
/// biases) are stored with a leading dimension of 8, so that the streamed kernel updates them with
/// whole 4-wide packets (Eigen runs 6-row fixed-size blocks on 2-wide ones). Rows 6 and 7 are
/// scratch that nothing reads.
constexpr int padded_rows(int da) { return da == 6 ? 8 : da; }

/// A point's 3x3 block in closed form, V = L D L' (L unit lower triangular): the squared Cholesky
/// pivots are D's entries, so the test is pivots_ok()'s, and V^-1 = N' D^-1 N with N = L^-1, exactly
/// symmetric. Three divisions and no square root, where Eigen's LLT and its solve against the identity
/// took 7% of a VIO window's solve.
inline bool invert_spd3(const Eigen::Matrix3d& V, Eigen::Matrix3d* Vi) {
  const double max_diag = std::max({std::abs(V(0, 0)), std::abs(V(1, 1)), std::abs(V(2, 2))});
  const double tiny = 1e-12 * max_diag;
  const double d0 = V(0, 0);
  if (!(d0 > tiny)) return false;
  const double l10 = V(1, 0) / d0, l20 = V(2, 0) / d0;
  const double d1 = V(1, 1) - l10 * V(1, 0);
  if (!(d1 > tiny)) return false;
  const double l21 = (V(2, 1) - l20 * V(1, 0)) / d1;
  const double d2 = V(2, 2) - l20 * V(2, 0) - l21 * l21 * d1;
  if (!(d2 > tiny)) return false;
  const double e0 = 1.0 / d0, e1 = 1.0 / d1, e2 = 1.0 / d2;
  const double n10 = -l10, n21 = -l21, n20 = l10 * l21 - l20;
  Eigen::Matrix3d& X = *Vi;
  X(0, 0) = e0 + n10 * n10 * e1 + n20 * n20 * e2;
  X(1, 0) = X(0, 1) = n10 * e1 + n20 * n21 * e2;
  X(2, 0) = X(0, 2) = n20 * e2;
  X(1, 1) = e1 + n21 * n21 * e2;
  X(2, 1) = X(1, 2) = n21 * e2;
  X(2, 2) = e2;
  return X.allFinite();
}

template <int DP>
bool invert_landmark_block(const Eigen::Matrix<double, DP, DP>& V, const Eigen::Matrix<double, DP, 1>& bv, double* vinv,
                           double* b, Eigen::Matrix<double, DP, DP>* Vi) {
  if constexpr (DP == 3) {
    if (!invert_spd3(V, Vi)) return false;
  } else {
    const Eigen::LLT<Eigen::Matrix<double, DP, DP>> llt(V);
    if (llt.info() != Eigen::Success || !pivots_ok(llt.matrixLLT(), V)) return false;
    *Vi = llt.solve(Eigen::Matrix<double, DP, DP>::Identity());
    if (!Vi->allFinite()) return false;
  }
  Eigen::Map<Eigen::Matrix<double, DP, DP>> vinv_map(vinv);
  vinv_map = *Vi;
  Eigen::Map<Eigen::Matrix<double, DP, 1>> b_map(b);
  b_map = bv;
  return true;
}

/// S = LL' in place on the lower triangle (the upper one is not read). Eigen's LLT, with a block of 64
/// columns instead of its size / 8 rounded to 16: at n = 165 (a VIO window) 62 against 75 us, the
/// upper-triangle LLT 90 us (2026-12-16, this machine). False if S is not positive definite.
inline bool cholesky_lower_in_place(Eigen::MatrixXd& m) {
  constexpr Eigen::Index kBlock = 64;
  const Eigen::Index n = m.rows();
  for (Eigen::Index k = 0; k < n; k += kBlock) {
    const Eigen::Index b = std::min(kBlock, n - k), rest = n - k - b;
    auto A11 = m.block(k, k, b, b);
    if (Eigen::internal::llt_inplace<double, Eigen::Lower>::unblocked(A11) >= 0) return false;
    if (rest > 0) {
      auto A21 = m.block(k + b, k, rest, b);
      A11.adjoint().triangularView<Eigen::Upper>().solveInPlace<Eigen::OnTheRight>(A21);
      m.block(k + b, k + b, rest, rest).selfadjointView<Eigen::Lower>().rankUpdate(A21, -1.0);
    }
  }
  return true;
}

/// A per-thread running sum on its own cache line (adjacent doubles written by two threads in a hot
/// loop would bounce the line between the cores).
struct alignas(64) PaddedSum {
  double v = 0.0;
};
constexpr int kMaxLandmarkDim = 16;


}  // namespace sulvio::solver::detail
