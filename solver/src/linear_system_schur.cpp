// LinearSystem: the Schur complement, landmark by landmark (fixed-size kernels for the common
// shapes, a generic one), and the accumulation of the factors that touch no landmark.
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

// --- reduced system -----------------------------------------------------------------------------

void LinearSystem::accumulate_factor(const FactorInfo& info, double* S, double* g) const {
  // The factor's reduced Jacobian blocks side by side, Jc = [F_1 ... F_k], then Jc'Jc and Jc'r in one
  // product each, scattered into S's blocks: one product instead of one per slot pair (a marginal
  // prior over 11 variables has 66 pairs, each too small for Eigen's blocked product to pay off and
  // too large for its coefficient-wise one).
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using Map = Eigen::Map<const RowMat>;
  const Eigen::Map<const Eigen::VectorXd> r(res_.data() + info.res, info.rdim);
  if (info.nslots == 1) {  // a prior, a pose-only reprojection (tracking): one block, coefficient-wise
    const Slot& s0 = slots_[static_cast<std::size_t>(info.slot_begin)];
    if (s0.reduced_block < 0) return;
    const Map F(jac_.data() + s0.jac, info.rdim, s0.tdim);
    const BlockPos bp = pair_pos_[static_cast<std::size_t>(info.pair_begin)];
    Eigen::Map<Eigen::VectorXd>(g + reduced_offset_[static_cast<std::size_t>(s0.reduced_block)], s0.tdim).noalias() += F.transpose().lazyProduct(r);
    Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>(S + bp.pos, s0.tdim, s0.tdim, Eigen::OuterStride<>(bp.stride)).noalias() +=
        F.transpose().lazyProduct(F);
    return;
  }
  int cols = 0;
  for (int i = 0; i < info.nslots; ++i) {
    const Slot& si = slots_[static_cast<std::size_t>(info.slot_begin + i)];
    if (si.reduced_block >= 0) cols += si.tdim;
  }
  if (cols == 0) return;  // no free reduced variable (a point's factor with its pose constant)
  thread_local Eigen::MatrixXd Jc, H;
  thread_local Eigen::VectorXd gc;
  Jc.resize(info.rdim, cols);
  int c = 0;
  for (int i = 0; i < info.nslots; ++i) {
    const Slot& si = slots_[static_cast<std::size_t>(info.slot_begin + i)];
    if (si.reduced_block < 0) continue;
    Jc.middleCols(c, si.tdim) = Map(jac_.data() + si.jac, info.rdim, si.tdim);
    c += si.tdim;
  }
  H.setZero(cols, cols);  // the upper triangle only: S's diagonal blocks are read on and above the diagonal
  H.selfadjointView<Eigen::Upper>().rankUpdate(Jc.transpose());
  gc.resize(cols);
  gc.noalias() = Jc.transpose() * r;
  int pair = info.pair_begin;
  int ci = 0;
  for (int i = 0; i < info.nslots; ++i) {
    const Slot& si = slots_[static_cast<std::size_t>(info.slot_begin + i)];
    if (si.reduced_block < 0) continue;
    Eigen::Map<Eigen::VectorXd>(g + reduced_offset_[static_cast<std::size_t>(si.reduced_block)], si.tdim) += gc.segment(ci, si.tdim);
    int cj = ci;
    for (int j = i; j < info.nslots; ++j) {
      const Slot& sj = slots_[static_cast<std::size_t>(info.slot_begin + j)];
      if (sj.reduced_block < 0) continue;
      const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
      if (si.reduced_block <= sj.reduced_block) {
        Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>(S + bp.pos, si.tdim, sj.tdim, Eigen::OuterStride<>(bp.stride)) +=
            H.block(ci, cj, si.tdim, sj.tdim);
      } else {
        Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>(S + bp.pos, sj.tdim, si.tdim, Eigen::OuterStride<>(bp.stride)) +=
            H.block(ci, cj, si.tdim, sj.tdim).transpose();
      }
      cj += sj.tdim;
    }
    ci += si.tdim;
  }
}

template <int R, int DP, int DA>
bool LinearSystem::eliminate_landmark(int p, double* S, double* g, const double* d_elim) {
  constexpr bool kFixed = R > 0;
  const Landmark& lm = elim_[static_cast<std::size_t>(p)];
  const int dp = lm.dim;
  double* W = landmark_w_.data() + lm.w_offset;
  std::fill(W, W + dp * lm.w_cols, 0.0);
  double* b = landmark_rhs_.data() + (lm.col - nr_);
  double* Vinv = vinv_.data() + vinv_off_[static_cast<std::size_t>(p)];

  if constexpr (kFixed) {
    Eigen::Matrix<double, DP, DP> V = Eigen::Matrix<double, DP, DP>::Zero();
    Eigen::Matrix<double, DP, 1> bv = Eigen::Matrix<double, DP, 1>::Zero();
    for (int k = 0; k < DP; ++k) V(k, k) = d_elim ? d_elim[k] : 0.0;
    // V first: a landmark whose block is not positive definite must leave S and g untouched.
    for (int fi : lm.factors) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      const Eigen::Map<const Eigen::Matrix<double, R, 1>> r(res_.data() + info.res);
      const ConstRowMap<R, DP> E(jac_.data() + slots_[static_cast<std::size_t>(info.elim_slot)].jac);
      V.noalias() += E.transpose().lazyProduct(E);
      bv.noalias() += E.transpose().lazyProduct(r);
    }
    Eigen::Matrix<double, DP, DP> Vi;
    if (!invert_landmark_block<DP>(V, bv, Vinv, b, &Vi)) return false;
    for (int fi : lm.factors) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      const Eigen::Map<const Eigen::Matrix<double, R, 1>> r(res_.data() + info.res);
      const ConstRowMap<R, DP> E(jac_.data() + slots_[static_cast<std::size_t>(info.elim_slot)].jac);
      int pair = info.pair_begin;
      for (int i = 0; i < info.nslots; ++i) {
        const Slot& si = slots_[static_cast<std::size_t>(info.slot_begin + i)];
        if (si.reduced_block < 0) continue;
        const ConstRowMap<R, DA> Fi(jac_.data() + si.jac);
        Eigen::Map<Eigen::Matrix<double, DA, DP>>(W + DP * DA * si.position_in_landmark).noalias() += Fi.transpose().lazyProduct(E);
        Eigen::Map<Eigen::Matrix<double, DA, 1>>(g + reduced_offset_[static_cast<std::size_t>(si.reduced_block)]).noalias() += Fi.transpose().lazyProduct(r);
        for (int j = i; j < info.nslots; ++j) {
          const Slot& sj = slots_[static_cast<std::size_t>(info.slot_begin + j)];
          if (sj.reduced_block < 0) continue;
          const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
          const ConstRowMap<R, DA> Fj(jac_.data() + sj.jac);
          StridedBlock<DA, DA> blk(S + bp.pos, DA, DA, Eigen::OuterStride<>(bp.stride));
          if (si.reduced_block <= sj.reduced_block) {
            blk.noalias() += Fi.transpose().lazyProduct(Fj);
          } else {
            blk.noalias() += Fj.transpose().lazyProduct(Fi);
          }
        }
      }
    }
    // With Wt_a = W_a' (stored DA x DP, column-major so the products vectorize along columns of S):
    // S(a_i, a_j) -= Wt_i (Wt_j Vinv)' ;  g_a -= Wt_a Vinv b.
    const int n = static_cast<int>(lm.reduced_blocks.size());
    thread_local std::vector<double> zbuf;
    zbuf.resize(static_cast<std::size_t>(DP * DA * n));
    const Eigen::Matrix<double, DP, 1> vb = Vi * bv;
    for (int j = 0; j < n; ++j) {
      const Eigen::Map<const Eigen::Matrix<double, DA, DP>> Wtj(W + DP * DA * j);
      Eigen::Map<Eigen::Matrix<double, DA, DP>>(zbuf.data() + DP * DA * j).noalias() = Wtj.lazyProduct(Vi);
      Eigen::Map<Eigen::Matrix<double, DA, 1>>(g + reduced_offset_[static_cast<std::size_t>(lm.reduced_blocks[static_cast<std::size_t>(j)])]).noalias() -=
          Wtj.lazyProduct(vb);
    }
    int pair = lm.pair_begin;
    for (int i = 0; i < n; ++i) {
      const Eigen::Map<const Eigen::Matrix<double, DA, DP>> Wti(W + DP * DA * i);
      for (int j = i; j < n; ++j) {
        const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
        StridedBlock<DA, DA>(S + bp.pos, DA, DA, Eigen::OuterStride<>(bp.stride)).noalias() -=
            Wti.lazyProduct(Eigen::Map<const Eigen::Matrix<double, DA, DP>>(zbuf.data() + DP * DA * j).transpose());
      }
    }
    return true;
  } else {
    // Generic sizes.
    using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
    const int n = static_cast<int>(lm.reduced_blocks.size());
    std::vector<int> woff(static_cast<std::size_t>(n) + 1, 0);
    for (int j = 0; j < n; ++j) woff[static_cast<std::size_t>(j) + 1] = woff[static_cast<std::size_t>(j)] + dp * reduced_dim_[static_cast<std::size_t>(lm.reduced_blocks[static_cast<std::size_t>(j)])];
    Eigen::MatrixXd V = Eigen::MatrixXd::Zero(dp, dp);
    Eigen::VectorXd bv = Eigen::VectorXd::Zero(dp);
    for (int k = 0; k < dp; ++k) V(k, k) = d_elim ? d_elim[k] : 0.0;
    for (int fi : lm.factors) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      const Eigen::Map<const Eigen::VectorXd> r(res_.data() + info.res, info.rdim);
      const Eigen::Map<const RowMat> E(jac_.data() + slots_[static_cast<std::size_t>(info.elim_slot)].jac, info.rdim, dp);
      V.noalias() += E.transpose() * E;
      bv.noalias() += E.transpose() * r;
      for (int i = 0; i < info.nslots; ++i) {
        const Slot& si = slots_[static_cast<std::size_t>(info.slot_begin + i)];
        if (si.reduced_block < 0) continue;
        const Eigen::Map<const RowMat> Fi(jac_.data() + si.jac, info.rdim, si.tdim);
        Eigen::Map<Eigen::MatrixXd>(W + woff[static_cast<std::size_t>(si.position_in_landmark)], si.tdim, dp).noalias() += Fi.transpose() * E;
      }
    }
    const Eigen::LLT<Eigen::MatrixXd> llt(V);
    if (llt.info() != Eigen::Success || !pivots_ok(llt.matrixLLT(), V)) return false;
    const Eigen::MatrixXd Vi = llt.solve(Eigen::MatrixXd::Identity(dp, dp));
    if (!Vi.allFinite()) return false;
    for (int fi : lm.factors) accumulate_factor(finfo_[static_cast<std::size_t>(fi)], S, g);
    Eigen::Map<Eigen::MatrixXd>(Vinv, dp, dp) = Vi;
    Eigen::Map<Eigen::VectorXd>(b, dp) = bv;
    const Eigen::VectorXd vb = Vi * bv;
    std::vector<Eigen::MatrixXd> Z(static_cast<std::size_t>(n));
    for (int j = 0; j < n; ++j) {
      const int da = reduced_dim_[static_cast<std::size_t>(lm.reduced_blocks[static_cast<std::size_t>(j)])];
      const Eigen::Map<const Eigen::MatrixXd> Wtj(W + woff[static_cast<std::size_t>(j)], da, dp);
      Z[static_cast<std::size_t>(j)] = Vi * Wtj.transpose();
      Eigen::Map<Eigen::VectorXd>(g + reduced_offset_[static_cast<std::size_t>(lm.reduced_blocks[static_cast<std::size_t>(j)])], da).noalias() -= Wtj * vb;
    }
    int pair = lm.pair_begin;
    for (int i = 0; i < n; ++i) {
      const int dai = reduced_dim_[static_cast<std::size_t>(lm.reduced_blocks[static_cast<std::size_t>(i)])];
      const Eigen::Map<const Eigen::MatrixXd> Wti(W + woff[static_cast<std::size_t>(i)], dai, dp);
      for (int j = i; j < n; ++j) {
        const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
        const int daj = reduced_dim_[static_cast<std::size_t>(lm.reduced_blocks[static_cast<std::size_t>(j)])];
        Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>(S + bp.pos, dai, daj, Eigen::OuterStride<>(bp.stride)).noalias() -=
            Wti * Z[static_cast<std::size_t>(j)];
      }
    }
    return true;
  }
}

// Landmarks whose factors each touch one reduced block a_f (BAL, mono/stereo reprojection): with
// P_f = E_f V^-1 (R x DP) and M_fg = P_f E_g' (R x R), the Schur complement's contribution is
//   S(a_f, a_f) += F_f' (I - M_ff) F_f,   S(a_f, a_g) -= F_f' M_fg F_g  (f < g),
//   g_a_f += F_f' (r_f - P_f E'r),
// the rank-R form of W' V^-1 W that also folds in F'F: (R x R) products instead of (DA x DP x DA).
template <int R, int DP, int DA>
bool LinearSystem::eliminate_landmark_rank(int p, double* S, double* g, const double* d_elim) {
  const Landmark& lm = elim_[static_cast<std::size_t>(p)];
  double* W = landmark_w_.data() + lm.w_offset;
  std::fill(W, W + DP * lm.w_cols, 0.0);
  double* b = landmark_rhs_.data() + (lm.col - nr_);
  double* Vinv = vinv_.data() + vinv_off_[static_cast<std::size_t>(p)];
  const std::size_t nf = lm.factors.size();
  Eigen::Matrix<double, DP, DP> V = Eigen::Matrix<double, DP, DP>::Zero();
  Eigen::Matrix<double, DP, 1> bv = Eigen::Matrix<double, DP, 1>::Zero();
  for (int k = 0; k < DP; ++k) V(k, k) = d_elim ? d_elim[k] : 0.0;
  // Each factor's reduced slot, found once (the pair loop below visits every factor nf times).
  thread_local std::vector<const Slot*> fslot;
  fslot.resize(nf);
  for (std::size_t f = 0; f < nf; ++f) fslot[f] = &slots_[static_cast<std::size_t>(reduced_slot_of(lm.factors[f]))];
  for (std::size_t f = 0; f < nf; ++f) {
    const FactorInfo& info = finfo_[static_cast<std::size_t>(lm.factors[f])];
    const ConstRowMap<R, DP> E(jac_.data() + slots_[static_cast<std::size_t>(info.elim_slot)].jac);
    const Eigen::Map<const Eigen::Matrix<double, R, 1>> r(res_.data() + info.res);
    V.noalias() += E.transpose().lazyProduct(E);
    bv.noalias() += E.transpose().lazyProduct(r);
    const Slot& s = *fslot[f];
    Eigen::Map<Eigen::Matrix<double, DA, DP>>(W + DP * DA * s.position_in_landmark).noalias() +=
        ConstRowMap<R, DA>(jac_.data() + s.jac).transpose().lazyProduct(E);
  }
  Eigen::Matrix<double, DP, DP> Vi;
  if (!invert_landmark_block<DP>(V, bv, Vinv, b, &Vi)) return false;
  const Eigen::Matrix<double, DP, 1> vb = Vi.lazyProduct(bv);
  // Per factor: P_f, F_f, its block, and the gradient term.
  thread_local std::vector<double> pbuf;
  pbuf.resize(nf * R * DP);
  for (std::size_t f = 0; f < nf; ++f) {
    const FactorInfo& info = finfo_[static_cast<std::size_t>(lm.factors[f])];
    const ConstRowMap<R, DP> E(jac_.data() + slots_[static_cast<std::size_t>(info.elim_slot)].jac);
    Eigen::Map<Eigen::Matrix<double, R, DP>> P(pbuf.data() + f * R * DP);
    P.noalias() = E.lazyProduct(Vi);
    const Slot& s = *fslot[f];
    const ConstRowMap<R, DA> F(jac_.data() + s.jac);
    const Eigen::Map<const Eigen::Matrix<double, R, 1>> r(res_.data() + info.res);
    const Eigen::Matrix<double, R, 1> q = r - E.lazyProduct(vb);
    Eigen::Map<Eigen::Matrix<double, DA, 1>>(g + reduced_offset_[static_cast<std::size_t>(s.reduced_block)]).noalias() += F.transpose().lazyProduct(q);
  }
  int pair = lm.fpair_begin;
  for (std::size_t f = 0; f < nf; ++f) {
    const Eigen::Map<const Eigen::Matrix<double, R, DP>> Pf(pbuf.data() + f * R * DP);
    const Slot& sf = *fslot[f];
    const ConstRowMap<R, DA> Ff(jac_.data() + sf.jac);
    for (std::size_t h = f; h < nf; ++h) {
      const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
      const FactorInfo& ih = finfo_[static_cast<std::size_t>(lm.factors[h])];
      const ConstRowMap<R, DP> Eh(jac_.data() + slots_[static_cast<std::size_t>(ih.elim_slot)].jac);
      const Slot& sh = *fslot[h];
      const ConstRowMap<R, DA> Fh(jac_.data() + sh.jac);
      StridedBlock<DA, DA> blk(S + bp.pos, DA, DA, Eigen::OuterStride<>(bp.stride));
      Eigen::Matrix<double, R, R> M = Pf.lazyProduct(Eh.transpose());
      if (h == f) {
        M = Eigen::Matrix<double, R, R>::Identity() - M;
        const Eigen::Matrix<double, R, DA> T = M.lazyProduct(Ff);
        blk.noalias() += Ff.transpose().lazyProduct(T);
      } else if (sf.reduced_block < sh.reduced_block) {
        const Eigen::Matrix<double, R, DA> T = M.lazyProduct(Fh);
        blk.noalias() -= Ff.transpose().lazyProduct(T);
      } else if (sf.reduced_block > sh.reduced_block) {
        const Eigen::Matrix<double, R, DA> T = M.transpose().lazyProduct(Ff);
        blk.noalias() -= Fh.transpose().lazyProduct(T);
      } else {
        // Two factors on the same block (a camera observing the point twice): X + X'.
        const Eigen::Matrix<double, R, DA> T = M.lazyProduct(Fh);
        const Eigen::Matrix<double, DA, DA> X = Ff.transpose().lazyProduct(T);
        blk.noalias() -= X + X.transpose();
      }
    }
  }
  return true;
}

bool LinearSystem::eliminate_landmark_streamed(int p, double* S, double* g, const double* d_elim) {
  // Pose-side quantities have 6 rows, padded to 8 (rows 6 and 7 are scratch) so that Eigen runs them
  // on whole 4-wide packets: F's two rows are read 8 entries wide (the 2 past each row are the next
  // row's or E's, of the same factor), and S's 6-row blocks have a leading dimension of 8
  // (padded_rows()).
  constexpr int DP = 3, DA = 6, PA = 8;
  static_assert(padded_rows(DA) == PA, "S's pose blocks are padded to 8 rows");
  using Mat86 = Eigen::Matrix<double, PA, DA>;
  using Mat83 = Eigen::Matrix<double, PA, DP>;
  using Vec8d = Eigen::Matrix<double, PA, 1>;
  using F8 = Eigen::Map<const Eigen::Matrix<double, PA, 2>, 0, Eigen::OuterStride<DA>>;  // F' with 2 scratch rows
  const Landmark& lm = elim_[static_cast<std::size_t>(p)];
  const int nb = static_cast<int>(lm.reduced_blocks.size());
  Mat86 H[kMaxStreamedBlocks];
  Mat83 Wt[kMaxStreamedBlocks];
  Vec8d gl[kMaxStreamedBlocks];
  for (int j = 0; j < nb; ++j) H[j].setZero(), Wt[j].setZero(), gl[j].setZero();
  Eigen::Matrix<double, DP, DP> V = Eigen::Matrix<double, DP, DP>::Zero();
  Eigen::Matrix<double, DP, 1> bv = Eigen::Matrix<double, DP, 1>::Zero();
  for (int k = 0; k < DP; ++k) V(k, k) = d_elim ? d_elim[k] : 0.0;
  const std::size_t kb = static_cast<std::size_t>(lm.first_pos), ke = kb + lm.factors.size();
  for (std::size_t k = kb; k < ke; ++k) {
    const FixedLin& x = fixed_lin_[k];
    const ConstRowMap<2, DP> E(jac_.data() + x.jac1);
    const ConstRowMap<2, DA> F(jac_.data() + x.jac0);
    const F8 Ft(jac_.data() + x.jac0);
    const Eigen::Map<const Eigen::Matrix<double, 2, 1>> r(res_.data() + x.res);
    V.noalias() += E.transpose().lazyProduct(E);
    bv.noalias() += E.transpose().lazyProduct(r);
    Wt[x.local0].noalias() += Ft.lazyProduct(E);
    H[x.local0].noalias() += Ft.lazyProduct(F);
    gl[x.local0].noalias() += Ft.lazyProduct(r);
  }
  // Nothing is written into S or g before V is known to be positive definite.
  Eigen::Matrix<double, DP, DP> Vi;
  if (!invert_landmark_block<DP>(V, bv, vinv_.data() + vinv_off_[static_cast<std::size_t>(p)], landmark_rhs_.data() + (lm.col - nr_), &Vi))
    return false;
  const Eigen::Matrix<double, DP, 1> vb = Vi * bv;
  double* W = landmark_w_.data() + lm.w_offset;  // W_j' (6x3 column-major) per block, for the back-substitution
  Mat83 Z[kMaxStreamedBlocks];
  for (int j = 0; j < nb; ++j) {
    Eigen::Map<Eigen::Matrix<double, DA, DP>>(W + DP * DA * j) = Wt[j].topRows<DA>();
    Z[j].noalias() = Wt[j].lazyProduct(Vi);
    const Vec8d gj = gl[j] - Wt[j].lazyProduct(vb);
    Eigen::Map<Eigen::Matrix<double, DA, 1>>(g + reduced_offset_[static_cast<std::size_t>(lm.reduced_blocks[static_cast<std::size_t>(j)])]) += gj.head<DA>();
  }
  int pair = lm.pair_begin;
  for (int i = 0; i < nb; ++i) {
    for (int j = i; j < nb; ++j) {
      const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
      Eigen::Map<Mat86> blk(S + bp.pos);  // the whole padded block, rows 6 and 7 scratch
      if (i == j) {
        blk.noalias() += H[i] - Wt[i].lazyProduct(Z[j].topRows<DA>().transpose());
      } else {
        blk.noalias() -= Wt[i].lazyProduct(Z[j].topRows<DA>().transpose());
      }
    }
  }
  return true;
}

// The kernels solve() dispatches to (kernel_for()).
template bool LinearSystem::eliminate_landmark<2, 3, 9>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark<2, 3, 6>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark<2, 1, 6>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark<4, 3, 6>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark<0, 0, 0>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark_rank<2, 3, 9>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark_rank<2, 3, 6>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark_rank<2, 1, 6>(int, double*, double*, const double*);
template bool LinearSystem::eliminate_landmark_rank<4, 3, 6>(int, double*, double*, const double*);

}  // namespace sulvio::solver
