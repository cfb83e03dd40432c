#include "linear_system.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>

#include "cholmod_backend.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::solver {
namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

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
int kernel_for(int r, int dp, int da) {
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
template <int DP>
bool invert_landmark_block(const Eigen::Matrix<double, DP, DP>& V, const Eigen::Matrix<double, DP, 1>& bv, double* vinv,
                           double* b, Eigen::Matrix<double, DP, DP>* Vi) {
  const Eigen::LLT<Eigen::Matrix<double, DP, DP>> llt(V);
  if (llt.info() != Eigen::Success || !pivots_ok(llt.matrixLLT(), V)) return false;
  *Vi = llt.solve(Eigen::Matrix<double, DP, DP>::Identity());
  if (!Vi->allFinite()) return false;
  Eigen::Map<Eigen::Matrix<double, DP, DP>> vinv_map(vinv);
  vinv_map = *Vi;
  Eigen::Map<Eigen::Matrix<double, DP, 1>> b_map(b);
  b_map = bv;
  return true;
}

/// A per-thread running sum on its own cache line (adjacent doubles written by two threads in a hot
/// loop would bounce the line between the cores).
struct alignas(64) PaddedSum {
  double v = 0.0;
};
constexpr int kMaxLandmarkDim = 16;

}  // namespace

LinearSystem::LinearSystem(const Problem& problem, const Values& values, const SolverOptions& options, ThreadPool* pool)
    : problem_(problem), options_(options) {
  if (!pool) own_pool_ = std::make_unique<ThreadPool>(options.num_threads);
  pool_ = pool ? pool : own_pool_.get();
  rebuild(values);
}

void LinearSystem::rebuild(const Values& values) {
  const Problem& problem = problem_;
  const SolverOptions& options = options_;
  const auto& factors = problem.factors();
  const int nv = values.size();
  // Start from empty structure; the large numeric buffers below keep their capacity (assign), so a
  // window re-solved with a new structure does not fault in fresh pages every time.
  nr_ = ne_ = 0;
  red_var_.clear(), red_off_.clear(), red_dim_.clear();
  slots_.clear(), finfo_.clear(), plain_factors_.clear(), elim_.clear(), pair_pos_.clear(), vinv_off_.clear();
  col_blocks_.clear(), col_rowoff_.clear(), forder_.clear();
  factorized_ = undamped_ = false;
  sparse_flop_ratio_ = 0.0;

  // 1. Which variables to eliminate: marked, not constant, and never two in one factor.
  std::vector<char> elim(static_cast<std::size_t>(nv), 0);
  for (VarId v = 0; v < nv; ++v)
    elim[static_cast<std::size_t>(v)] = problem.eliminate(v) && !values.is_constant(v) && !values.is_removed(v);
  for (const auto& f : factors) {
    if (!f.active()) continue;
    SULVIO_ASSERT(static_cast<int>(f.vars.size()) == f.factor->num_variables(), "factor variable count mismatch");
    SULVIO_ASSERT(f.factor->num_variables() <= kMaxSlots, "factor has too many variables");
    int count = 0;
    for (std::size_t i = 0; i < f.vars.size(); ++i) {
      const VarId v = f.vars[i];
      SULVIO_ASSERT(v >= 0 && v < nv, "factor refers to an unknown variable");
      SULVIO_ASSERT(!values.is_removed(v), "an active factor refers to a removed variable");
      SULVIO_ASSERT(values.tangent_dim(v) == f.factor->tangent_dim(static_cast<int>(i)), "factor tangent dimension mismatch");
      for (std::size_t k = 0; k < i; ++k) SULVIO_ASSERT(f.vars[k] != v, "factor lists a variable twice");
      count += elim[static_cast<std::size_t>(v)];
    }
    if (f.sqrt_info.size() > 0) {
      SULVIO_ASSERT(f.sqrt_info.rows() == f.factor->residual_dim() && f.sqrt_info.cols() == f.factor->residual_dim(),
                    "sqrt_info must be residual_dim x residual_dim");
    }
    if (count > 1) {
      for (VarId v : f.vars) elim[static_cast<std::size_t>(v)] = 0;
    }
  }

  // 2. Columns: reduced blocks first, then eliminated ones.
  var_col_.assign(static_cast<std::size_t>(nv), -1);
  var_elim_.assign(static_cast<std::size_t>(nv), -1);
  for (VarId v = 0; v < nv; ++v) {
    if (values.is_constant(v) || values.is_removed(v) || elim[static_cast<std::size_t>(v)]) continue;
    red_var_.push_back(v);
    red_off_.push_back(nr_);
    red_dim_.push_back(values.tangent_dim(v));
    var_col_[static_cast<std::size_t>(v)] = nr_;
    nr_ += values.tangent_dim(v);
  }
  std::vector<int> var_red(static_cast<std::size_t>(nv), -1);
  for (std::size_t k = 0; k < red_var_.size(); ++k) var_red[static_cast<std::size_t>(red_var_[k])] = static_cast<int>(k);
  int col = nr_;
  for (VarId v = 0; v < nv; ++v) {
    if (!elim[static_cast<std::size_t>(v)]) continue;
    Landmark lm;
    lm.var = v;
    lm.dim = values.tangent_dim(v);
    SULVIO_ASSERT(lm.dim <= kMaxLandmarkDim, "eliminated variables must have at most 16 dimensions");
    lm.col = col;
    var_col_[static_cast<std::size_t>(v)] = col;
    var_elim_[static_cast<std::size_t>(v)] = static_cast<int>(elim_.size());
    col += lm.dim;
    elim_.push_back(std::move(lm));
  }
  ne_ = col - nr_;

  // 3. Slots, residual and Jacobian storage.
  std::int64_t res_size = 0, jac_size = 0;
  for (std::size_t fi = 0; fi < factors.size(); ++fi) {
    const auto& f = factors[fi];
    FactorInfo info;
    info.rdim = f.active() ? f.factor->residual_dim() : 0;
    info.res = static_cast<int>(res_size);
    info.slot_begin = static_cast<int>(slots_.size());
    info.nslots = f.active() ? static_cast<int>(f.vars.size()) : 0;
    info.elim_slot = -1;
    info.pair_begin = 0;
    if (!f.active()) {  // a removed factor keeps its index with an empty entry
      finfo_.push_back(info);
      continue;
    }
    for (std::size_t i = 0; i < f.vars.size(); ++i) {
      const VarId v = f.vars[i];
      Slot s;
      s.var = v;
      s.tdim = values.tangent_dim(v);
      s.col = var_col_[static_cast<std::size_t>(v)];
      s.red = var_red[static_cast<std::size_t>(v)];
      s.local = -1;
      s.jac = static_cast<int>(jac_size);
      if (s.col >= 0) jac_size += info.rdim * s.tdim;
      if (var_elim_[static_cast<std::size_t>(v)] >= 0) {
        info.elim_slot = static_cast<int>(slots_.size());
        elim_[static_cast<std::size_t>(var_elim_[static_cast<std::size_t>(v)])].factors.push_back(static_cast<int>(fi));
      }
      slots_.push_back(s);
    }
    res_size += info.rdim;
    if (info.elim_slot < 0) plain_factors_.push_back(static_cast<int>(fi));
    finfo_.push_back(info);
  }
  SULVIO_ASSERT(jac_size < (std::int64_t(1) << 31), "problem too large for 32-bit Jacobian offsets");
  res_.assign(static_cast<std::size_t>(res_size), 0.0);
  jac_.assign(static_cast<std::size_t>(jac_size), 0.0);

  // 4. Landmarks: reduced blocks they see, local indices, W storage, kernel choice.
  std::int64_t w_size = 0;
  int vinv_size = 0;
  for (auto& lm : elim_) {
    for (int fi : lm.factors) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      for (int k = 0; k < info.nslots; ++k) {
        const Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
        if (s.red >= 0) lm.red.push_back(s.red);
      }
    }
    std::sort(lm.red.begin(), lm.red.end());
    lm.red.erase(std::unique(lm.red.begin(), lm.red.end()), lm.red.end());
    lm.w_cols = 0;
    int da_common = lm.red.empty() ? 0 : red_dim_[static_cast<std::size_t>(lm.red[0])];
    for (int a : lm.red) {
      lm.w_cols += red_dim_[static_cast<std::size_t>(a)];
      if (red_dim_[static_cast<std::size_t>(a)] != da_common) da_common = -1;
    }
    int r_common = lm.factors.empty() ? 0 : finfo_[static_cast<std::size_t>(lm.factors[0])].rdim;
    for (int fi : lm.factors) {
      FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      if (info.rdim != r_common) r_common = -1;
      for (int k = 0; k < info.nslots; ++k) {
        Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
        if (s.red >= 0) s.local = static_cast<int>(std::lower_bound(lm.red.begin(), lm.red.end(), s.red) - lm.red.begin());
      }
    }
    lm.kernel = (da_common > 0 && r_common > 0) ? kernel_for(r_common, lm.dim, da_common) : kGeneric;
    lm.use_rank_path = true;
    for (int fi : lm.factors) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      int reduced = 0;
      for (int k = 0; k < info.nslots; ++k) reduced += slots_[static_cast<std::size_t>(info.slot_begin + k)].red >= 0;
      if (reduced != 1) lm.use_rank_path = false;
    }
    if (lm.use_rank_path && lm.kernel != kGeneric) {
      // The rank-R form pays per factor pair, the W form per block pair (plus F'F per factor): pick the
      // cheaper in multiply-adds. BAL (one factor per block) takes rank-R; tracks with several factors
      // per block (stereo: two) take W unless the blocks are large.
      const double nf = static_cast<double>(lm.factors.size()), nb = static_cast<double>(lm.red.size());
      const double R = r_common, P = lm.dim, A = da_common;
      const double rank_cost = nf * (nf + 1) / 2 * (R * R * P + R * R * A + R * A * A) + nf * (R * P * P + A * R + A * R * P);
      const double w_cost = nb * (nb + 1) / 2 * (A * P * A) + nf * (A * A * R + A * R * P);
      lm.use_rank_path = rank_cost < w_cost;
    }
    lm.w_offset = static_cast<int>(w_size);
    w_size += static_cast<std::int64_t>(lm.dim) * lm.w_cols;
    vinv_off_.push_back(vinv_size);
    vinv_size += lm.dim * lm.dim;
  }
  // Residual and Jacobian storage in landmark order (each landmark's factors contiguous, plain factors
  // last), so that the Schur elimination streams through memory; BAL files, for one, list the
  // observations by camera.
  forder_.clear();
  for (const auto& lm : elim_) forder_.insert(forder_.end(), lm.factors.begin(), lm.factors.end());
  forder_.insert(forder_.end(), plain_factors_.begin(), plain_factors_.end());
  res_size = 0;
  jac_size = 0;
  for (int fi : forder_) {
    FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
    info.res = static_cast<int>(res_size);
    res_size += info.rdim;
    for (int k = 0; k < info.nslots; ++k) {
      Slot& sl = slots_[static_cast<std::size_t>(info.slot_begin + k)];
      sl.jac = static_cast<int>(jac_size);
      if (sl.col >= 0) jac_size += info.rdim * sl.tdim;
    }
  }
  w_.assign(static_cast<std::size_t>(w_size), 0.0);
  vinv_.assign(static_cast<std::size_t>(vinv_size), 0.0);
  bp_.assign(static_cast<std::size_t>(ne_), 0.0);
  landmark_ok_.assign(elim_.size(), 1);

  // 5. Block pattern of the reduced system: pairs within factors and within landmarks.
  const int nb = static_cast<int>(red_var_.size());
  std::vector<std::vector<int>> col_rows(static_cast<std::size_t>(nb));
  for (int a = 0; a < nb; ++a) col_rows[static_cast<std::size_t>(a)].push_back(a);
  for (const FactorInfo& info : finfo_) {
    for (int i = 0; i < info.nslots; ++i) {
      const int a = slots_[static_cast<std::size_t>(info.slot_begin + i)].red;
      if (a < 0) continue;
      for (int j = 0; j < info.nslots; ++j) {
        const int b = slots_[static_cast<std::size_t>(info.slot_begin + j)].red;
        if (b >= 0 && a < b) col_rows[static_cast<std::size_t>(b)].push_back(a);
      }
    }
  }
  for (const auto& lm : elim_) {
    for (std::size_t i = 0; i < lm.red.size(); ++i)
      for (std::size_t j = i + 1; j < lm.red.size(); ++j) col_rows[static_cast<std::size_t>(lm.red[j])].push_back(lm.red[i]);
  }
  for (auto& c : col_rows) {
    std::sort(c.begin(), c.end());
    c.erase(std::unique(c.begin(), c.end()), c.end());
  }

  // Backend: small systems are dense; larger ones go to CHOLMOD unless its symbolic analysis says the
  // factor fills in so much that dense Cholesky is cheaper (flop ratio measured, docs/solver.md).
  backend_ = options.linear_solver;
  if (backend_ == LinearSolverType::kAuto) backend_ = nr_ <= options.dense_max_dim ? LinearSolverType::kDense : LinearSolverType::kCholmod;
  if (nr_ == 0) backend_ = LinearSolverType::kDense;
  const bool auto_choice = options.linear_solver == LinearSolverType::kAuto && backend_ == LinearSolverType::kCholmod;

  // Accumulation storage: every block (a, b), a <= b, contiguous and column-major (stride da), in
  // block-column order. Contiguous blocks keep a landmark's updates within few cache lines; the
  // dense matrix or the CSC values for CHOLMOD are assembled from it once per solve.
  col_blocks_.resize(static_cast<std::size_t>(nb));
  col_rowoff_.resize(static_cast<std::size_t>(nb));
  s_size_ = 0;
  for (int b = 0; b < nb; ++b) {
    int rowoff = 0;
    for (int a : col_rows[static_cast<std::size_t>(b)]) {
      col_blocks_[static_cast<std::size_t>(b)].emplace_back(a, s_size_);
      col_rowoff_[static_cast<std::size_t>(b)].push_back(rowoff);
      s_size_ += static_cast<std::int64_t>(red_dim_[static_cast<std::size_t>(a)]) * red_dim_[static_cast<std::size_t>(b)];
      rowoff += red_dim_[static_cast<std::size_t>(a)];
    }
  }
  if (backend_ == LinearSolverType::kCholmod) {
    rowind_.clear();
    colptr_.assign(static_cast<std::size_t>(nr_) + 1, 0);
    std::int64_t nnz = 0;
    for (int b = 0; b < nb; ++b) {
      int stride = 0;
      for (int a : col_rows[static_cast<std::size_t>(b)]) stride += red_dim_[static_cast<std::size_t>(a)];
      for (int j = 0; j < red_dim_[static_cast<std::size_t>(b)]; ++j) {
        colptr_[static_cast<std::size_t>(red_off_[static_cast<std::size_t>(b)] + j)] = static_cast<int>(nnz);
        for (int a : col_rows[static_cast<std::size_t>(b)])
          for (int i = 0; i < red_dim_[static_cast<std::size_t>(a)]; ++i) rowind_.push_back(red_off_[static_cast<std::size_t>(a)] + i);
        nnz += stride;
      }
    }
    SULVIO_ASSERT(nnz < (std::int64_t(1) << 31), "reduced system too large for 32-bit CHOLMOD indices");
    colptr_[static_cast<std::size_t>(nr_)] = static_cast<int>(nnz);
    csc_values_.assign(static_cast<std::size_t>(nnz), 0.0);
    // The symbolic analysis depends on the pattern only: keep it when the pattern is unchanged.
    if (!cholmod_ || colptr_ != cholmod_colptr_ || rowind_ != cholmod_rowind_) {
      cholmod_ = std::make_unique<CholmodBackend>(nr_, colptr_, rowind_);
      cholmod_colptr_ = colptr_;
      cholmod_rowind_ = rowind_;
    }
    const double n = static_cast<double>(nr_);
    sparse_flop_ratio_ = cholmod_->flops() / (n * n * n / 3.0);
    if (auto_choice && sparse_flop_ratio_ >= options.dense_flop_ratio) {
      backend_ = LinearSolverType::kDense;
      csc_values_.clear();
    }
  }

  // 6. Positions of every block pair the accumulation touches.
  for (FactorInfo& info : finfo_) {
    info.pair_begin = static_cast<int>(pair_pos_.size());
    for (int i = 0; i < info.nslots; ++i) {
      const int a = slots_[static_cast<std::size_t>(info.slot_begin + i)].red;
      if (a < 0) continue;
      for (int j = i; j < info.nslots; ++j) {
        const int b = slots_[static_cast<std::size_t>(info.slot_begin + j)].red;
        if (b < 0) continue;
        pair_pos_.push_back(block(std::min(a, b), std::max(a, b)));
      }
    }
  }
  // Landmarks whose factors each touch one reduced block: positions per factor pair (f <= g).
  for (auto& lm : elim_) {
    if (!lm.use_rank_path || lm.kernel == kGeneric) continue;
    lm.fpair_begin = static_cast<int>(pair_pos_.size());
    for (std::size_t f = 0; f < lm.factors.size(); ++f) {
      for (std::size_t h = f; h < lm.factors.size(); ++h) {
        const int a = reduced_block_of(lm.factors[f]), b = reduced_block_of(lm.factors[h]);
        pair_pos_.push_back(block(std::min(a, b), std::max(a, b)));
      }
    }
  }
  for (auto& lm : elim_) {
    lm.pair_begin = static_cast<int>(pair_pos_.size());
    for (std::size_t i = 0; i < lm.red.size(); ++i)
      for (std::size_t j = i; j < lm.red.size(); ++j) pair_pos_.push_back(block(lm.red[i], lm.red[j]));
  }

  scale_.assign(static_cast<std::size_t>(nr_ + ne_), 1.0);
  diag_.assign(static_cast<std::size_t>(nr_ + ne_), 0.0);
  S_thread_.resize(static_cast<std::size_t>(pool_->size()));
  g_thread_.resize(static_cast<std::size_t>(pool_->size()));
}

LinearSystem::~LinearSystem() = default;

int LinearSystem::reduced_block_of(int fi) const {
  const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
  for (int k = 0; k < info.nslots; ++k) {
    const int r = slots_[static_cast<std::size_t>(info.slot_begin + k)].red;
    if (r >= 0) return r;
  }
  return -1;
}

int LinearSystem::reduced_slot_of(int fi) const {
  const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
  for (int k = 0; k < info.nslots; ++k)
    if (slots_[static_cast<std::size_t>(info.slot_begin + k)].red >= 0) return info.slot_begin + k;
  return -1;
}

LinearSystem::BlockPos LinearSystem::block(int a, int b) const {
  const auto& blocks = col_blocks_[static_cast<std::size_t>(b)];
  const auto it = std::lower_bound(blocks.begin(), blocks.end(), std::make_pair(a, std::int64_t(-1)));
  SULVIO_ASSERT(it != blocks.end() && it->first == a, "block not in the reduced pattern");
  return {it->second, red_dim_[static_cast<std::size_t>(a)]};
}

void LinearSystem::assemble(const double* S) {
  const int nb = static_cast<int>(red_var_.size());
  if (backend_ == LinearSolverType::kDense) {
    dense_S_.setZero(nr_, nr_);  // also clears the factor of the previous solve outside the pattern
    for (int b = 0; b < nb; ++b) {
      const int db = red_dim_[static_cast<std::size_t>(b)];
      for (const auto& [a, off] : col_blocks_[static_cast<std::size_t>(b)]) {
        const int da = red_dim_[static_cast<std::size_t>(a)];
        dense_S_.block(red_off_[static_cast<std::size_t>(a)], red_off_[static_cast<std::size_t>(b)], da, db) =
            Eigen::Map<const Eigen::MatrixXd>(S + off, da, db);
      }
    }
    return;
  }
  for (int b = 0; b < nb; ++b) {
    const int db = red_dim_[static_cast<std::size_t>(b)];
    const auto& blocks = col_blocks_[static_cast<std::size_t>(b)];
    for (std::size_t k = 0; k < blocks.size(); ++k) {
      const int a = blocks[k].first;
      const int da = red_dim_[static_cast<std::size_t>(a)];
      const double* src = S + blocks[k].second;
      for (int j = 0; j < db; ++j) {
        double* dst = csc_values_.data() + colptr_[static_cast<std::size_t>(red_off_[static_cast<std::size_t>(b)] + j)] +
                      col_rowoff_[static_cast<std::size_t>(b)][k];
        for (int i = 0; i < da; ++i) dst[i] = src[j * da + i];
      }
    }
  }
}

// --- evaluation ------------------------------------------------------------------------------------

namespace {
/// Whitening and Triggs' robust correction of one residual (and optionally its Jacobian blocks),
/// in place. Returns the factor's cost contribution 1/2 rho(|L r|^2).
/// y = L x for a 2x2 L without Eigen's dynamic-size machinery (the reprojection factors, the most
/// numerous by far); cols columns of a row-major 2 x cols block, in place.
inline void whiten2(const Eigen::MatrixXd& L, double* x, int cols) {
  const double a = L(0, 0), b = L(0, 1), c = L(1, 0), d = L(1, 1);
  for (int j = 0; j < cols; ++j) {
    const double x0 = x[j], x1 = x[cols + j];
    x[j] = a * x0 + b * x1;
    x[cols + j] = c * x0 + d * x1;
  }
}

double whiten_and_robustify(const FactorEntry& f, int rdim, double* r, double* const* J, const int* tdims, int nslots) {
  if (f.sqrt_info.size() > 0 && rdim == 2) {
    whiten2(f.sqrt_info, r, 1);
    if (J)
      for (int k = 0; k < nslots; ++k)
        if (J[k]) whiten2(f.sqrt_info, J[k], tdims[k]);
  } else if (f.sqrt_info.size() > 0) {
    // Products into thread-local scratch, so that no allocation happens per factor evaluation.
    thread_local std::vector<double> scratch;
    Eigen::Map<Eigen::VectorXd> rv(r, rdim);
    scratch.resize(static_cast<std::size_t>(rdim));
    Eigen::Map<Eigen::VectorXd> w(scratch.data(), rdim);
    w.noalias() = f.sqrt_info * rv;
    rv = w;
    if (J) {
      for (int k = 0; k < nslots; ++k) {
        if (!J[k]) continue;
        using RowMap = Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>;
        RowMap Jm(J[k], rdim, tdims[k]);
        scratch.resize(static_cast<std::size_t>(rdim * tdims[k]));
        RowMap Jw(scratch.data(), rdim, tdims[k]);
        Jw.noalias() = f.sqrt_info * Jm;
        Jm = Jw;
      }
    }
  }
  double sq = 0.0;
  for (int i = 0; i < rdim; ++i) sq += r[i] * r[i];
  if (!f.loss) return 0.5 * sq;
  double rho[3];
  f.loss->evaluate(sq, rho);
  // Triggs' correction as Ceres' Corrector: the curvature term only where rho'' > 0 (then D > 1);
  // where rho'' <= 0 (Huber and Cauchy outliers, Tukey) the residual and Jacobian are scaled by
  // sqrt(rho') alone, which keeps the model's Hessian positive semi-definite.
  const double sqrt_rho1 = std::sqrt(rho[1]);
  double alpha = 0.0;
  if (sq > 0.0 && rho[2] > 0.0) alpha = 1.0 - std::sqrt(1.0 + 2.0 * sq * rho[2] / rho[1]);
  if (J) {
    for (int k = 0; k < nslots; ++k) {
      if (!J[k]) continue;
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Jm(J[k], rdim, tdims[k]);
      if (alpha != 0.0) {
        Eigen::Map<const Eigen::VectorXd> rv(r, rdim);
        const Eigen::RowVectorXd rtJ = rv.transpose() * Jm;
        Jm -= (alpha / sq) * rv * rtJ;
      }
      Jm *= sqrt_rho1;
    }
  }
  const double rs = sqrt_rho1 / (1.0 - alpha);
  for (int i = 0; i < rdim; ++i) r[i] *= rs;
  return 0.5 * rho[0];
}
}  // namespace

bool LinearSystem::evaluate_cost(const Values& values, double* cost) {
  const auto& factors = problem_.factors();
  std::vector<PaddedSum> partial(static_cast<std::size_t>(pool_->size()));
  std::atomic<bool> ok{true};
  pool_->parallel_for(forder_.size(), [&](int t, std::size_t k0) {
    const std::size_t fi = static_cast<std::size_t>(forder_[k0]);
    const FactorInfo& info = finfo_[fi];
    const double* params[kMaxSlots];
    for (int k = 0; k < info.nslots; ++k) params[k] = values.data(slots_[static_cast<std::size_t>(info.slot_begin + k)].var);
    alignas(64) double r[64];  // aligned: Eigen peels a dynamic Map by its address, which ASLR moves
    double* rp = info.rdim <= 64 ? r : nullptr;
    std::vector<double> big;
    if (!rp) {
      big.resize(static_cast<std::size_t>(info.rdim));
      rp = big.data();
    }
    if (!factors[fi].factor->evaluate(params, rp, nullptr)) {
      ok = false;
      return;
    }
    partial[static_cast<std::size_t>(t)].v += whiten_and_robustify(factors[fi], info.rdim, rp, nullptr, nullptr, 0);
  });
  double c = 0.0;
  for (const PaddedSum& p : partial) c += p.v;
  *cost = c;
  return ok && std::isfinite(c);
}

bool LinearSystem::linearize(const Values& values, double* cost, bool compute_scaling) {
  const auto& factors = problem_.factors();
  const int ncols = nr_ + ne_;
  const int nt = pool_->size();
  // Per-thread column statistics: squared column norms and J^T r of the stored Jacobian.
  auto& colsq = colsq_thread_;
  auto& grad = grad_thread_;
  colsq.resize(static_cast<std::size_t>(nt));
  grad.resize(static_cast<std::size_t>(nt));
  for (int t = 0; t < nt; ++t) colsq[static_cast<std::size_t>(t)].clear(), grad[static_cast<std::size_t>(t)].clear();
  std::vector<PaddedSum> partial(static_cast<std::size_t>(nt));
  std::atomic<bool> ok{true};
  const bool scale_now = !compute_scaling;
  pool_->parallel_for(forder_.size(), [&](int t, std::size_t k0) {
    const std::size_t fi = static_cast<std::size_t>(forder_[k0]);
    auto& cs = colsq[static_cast<std::size_t>(t)];
    auto& gr = grad[static_cast<std::size_t>(t)];
    if (cs.empty()) cs.assign(static_cast<std::size_t>(ncols), 0.0), gr.assign(static_cast<std::size_t>(ncols), 0.0);
    const FactorInfo& info = finfo_[fi];
    const double* params[kMaxSlots];
    double* J[kMaxSlots];
    int tdims[kMaxSlots];
    for (int k = 0; k < info.nslots; ++k) {
      const Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
      params[k] = values.data(s.var);
      J[k] = s.col >= 0 ? jac_.data() + s.jac : nullptr;
      tdims[k] = s.tdim;
    }
    double* r = res_.data() + info.res;
    if (!factors[fi].factor->evaluate(params, r, J)) {
      ok = false;
      return;
    }
    partial[static_cast<std::size_t>(t)].v += whiten_and_robustify(factors[fi], info.rdim, r, J, tdims, info.nslots);
    for (int k = 0; k < info.nslots; ++k) {
      const Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
      if (s.col < 0) continue;
      double* Jk = J[k];
      for (int c = 0; c < s.tdim; ++c) {
        const double sc = scale_now ? scale_[static_cast<std::size_t>(s.col + c)] : 1.0;
        double n2 = 0.0, g = 0.0;
        for (int i = 0; i < info.rdim; ++i) {
          double& v = Jk[i * s.tdim + c];
          v *= sc;
          n2 += v * v;
          g += v * r[i];
        }
        cs[static_cast<std::size_t>(s.col + c)] += n2;
        gr[static_cast<std::size_t>(s.col + c)] += g;
      }
    }
  });
  double c = 0.0;
  for (const PaddedSum& p : partial) c += p.v;
  *cost = c;
  if (!ok || !std::isfinite(c)) return false;

  std::vector<double>& n2 = colsq_;
  std::vector<double>& g = grad_;
  n2.assign(static_cast<std::size_t>(ncols), 0.0);
  g.assign(static_cast<std::size_t>(ncols), 0.0);
  for (int t = 0; t < nt; ++t) {
    if (colsq[static_cast<std::size_t>(t)].empty()) continue;
    for (int i = 0; i < ncols; ++i) n2[static_cast<std::size_t>(i)] += colsq[static_cast<std::size_t>(t)][static_cast<std::size_t>(i)], g[static_cast<std::size_t>(i)] += grad[static_cast<std::size_t>(t)][static_cast<std::size_t>(i)];
  }
  if (compute_scaling) {
    // Jacobi scaling from the unscaled column norms (Ceres: 1 / (1 + |J_col|)), then scale J.
    if (options_.jacobi_scaling) {
      for (int i = 0; i < ncols; ++i) scale_[static_cast<std::size_t>(i)] = 1.0 / (1.0 + std::sqrt(n2[static_cast<std::size_t>(i)]));
    } else {
      std::fill(scale_.begin(), scale_.end(), 1.0);
    }
    pool_->parallel_for(forder_.size(), [&](int, std::size_t k0) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(forder_[k0])];
      for (int k = 0; k < info.nslots; ++k) {
        const Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
        if (s.col < 0) continue;
        double* Jk = jac_.data() + s.jac;
        for (int i = 0; i < info.rdim; ++i)
          for (int cc = 0; cc < s.tdim; ++cc) Jk[i * s.tdim + cc] *= scale_[static_cast<std::size_t>(s.col + cc)];
      }
    });
    for (int i = 0; i < ncols; ++i) {
      const double sc = scale_[static_cast<std::size_t>(i)];
      n2[static_cast<std::size_t>(i)] *= sc * sc;
      g[static_cast<std::size_t>(i)] *= sc;
    }
  }
  gradient_max_norm_ = 0.0;
  for (int i = 0; i < ncols; ++i) {
    diag_[static_cast<std::size_t>(i)] = std::clamp(n2[static_cast<std::size_t>(i)], options_.min_lm_diagonal, options_.max_lm_diagonal);
    gradient_max_norm_ = std::max(gradient_max_norm_, std::abs(g[static_cast<std::size_t>(i)] / scale_[static_cast<std::size_t>(i)]));
  }
  return true;
}

// --- reduced system -----------------------------------------------------------------------------

void LinearSystem::accumulate_factor(const FactorInfo& info, double* S, double* g) const {
  using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using Map = Eigen::Map<const RowMat>;
  const Eigen::Map<const Eigen::VectorXd> r(res_.data() + info.res, info.rdim);
  int pair = info.pair_begin;
  for (int i = 0; i < info.nslots; ++i) {
    const Slot& si = slots_[static_cast<std::size_t>(info.slot_begin + i)];
    if (si.red < 0) continue;
    const Map Fi(jac_.data() + si.jac, info.rdim, si.tdim);
    Eigen::Map<Eigen::VectorXd>(g + red_off_[static_cast<std::size_t>(si.red)], si.tdim).noalias() += Fi.transpose() * r;
    for (int j = i; j < info.nslots; ++j) {
      const Slot& sj = slots_[static_cast<std::size_t>(info.slot_begin + j)];
      if (sj.red < 0) continue;
      const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
      const Map Fj(jac_.data() + sj.jac, info.rdim, sj.tdim);
      if (si.red <= sj.red) {
        Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>(S + bp.pos, si.tdim, sj.tdim, Eigen::OuterStride<>(bp.stride)).noalias() +=
            Fi.transpose() * Fj;
      } else {
        Eigen::Map<Eigen::MatrixXd, 0, Eigen::OuterStride<>>(S + bp.pos, sj.tdim, si.tdim, Eigen::OuterStride<>(bp.stride)).noalias() +=
            Fj.transpose() * Fi;
      }
    }
  }
}

template <int R, int DP, int DA>
bool LinearSystem::eliminate_landmark(int p, double* S, double* g, const double* d_elim) {
  constexpr bool kFixed = R > 0;
  const Landmark& lm = elim_[static_cast<std::size_t>(p)];
  const int dp = lm.dim;
  double* W = w_.data() + lm.w_offset;
  std::fill(W, W + dp * lm.w_cols, 0.0);
  double* b = bp_.data() + (lm.col - nr_);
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
        if (si.red < 0) continue;
        const ConstRowMap<R, DA> Fi(jac_.data() + si.jac);
        Eigen::Map<Eigen::Matrix<double, DA, DP>>(W + DP * DA * si.local).noalias() += Fi.transpose().lazyProduct(E);
        Eigen::Map<Eigen::Matrix<double, DA, 1>>(g + red_off_[static_cast<std::size_t>(si.red)]).noalias() += Fi.transpose().lazyProduct(r);
        for (int j = i; j < info.nslots; ++j) {
          const Slot& sj = slots_[static_cast<std::size_t>(info.slot_begin + j)];
          if (sj.red < 0) continue;
          const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
          const ConstRowMap<R, DA> Fj(jac_.data() + sj.jac);
          StridedBlock<DA, DA> blk(S + bp.pos, DA, DA, Eigen::OuterStride<>(bp.stride));
          if (si.red <= sj.red) {
            blk.noalias() += Fi.transpose().lazyProduct(Fj);
          } else {
            blk.noalias() += Fj.transpose().lazyProduct(Fi);
          }
        }
      }
    }
    // With Wt_a = W_a' (stored DA x DP, column-major so the products vectorize along columns of S):
    // S(a_i, a_j) -= Wt_i (Wt_j Vinv)' ;  g_a -= Wt_a Vinv b.
    const int n = static_cast<int>(lm.red.size());
    thread_local std::vector<double> zbuf;
    zbuf.resize(static_cast<std::size_t>(DP * DA * n));
    const Eigen::Matrix<double, DP, 1> vb = Vi * bv;
    for (int j = 0; j < n; ++j) {
      const Eigen::Map<const Eigen::Matrix<double, DA, DP>> Wtj(W + DP * DA * j);
      Eigen::Map<Eigen::Matrix<double, DA, DP>>(zbuf.data() + DP * DA * j).noalias() = Wtj.lazyProduct(Vi);
      Eigen::Map<Eigen::Matrix<double, DA, 1>>(g + red_off_[static_cast<std::size_t>(lm.red[static_cast<std::size_t>(j)])]).noalias() -=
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
    const int n = static_cast<int>(lm.red.size());
    std::vector<int> woff(static_cast<std::size_t>(n) + 1, 0);
    for (int j = 0; j < n; ++j) woff[static_cast<std::size_t>(j) + 1] = woff[static_cast<std::size_t>(j)] + dp * red_dim_[static_cast<std::size_t>(lm.red[static_cast<std::size_t>(j)])];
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
        if (si.red < 0) continue;
        const Eigen::Map<const RowMat> Fi(jac_.data() + si.jac, info.rdim, si.tdim);
        Eigen::Map<Eigen::MatrixXd>(W + woff[static_cast<std::size_t>(si.local)], si.tdim, dp).noalias() += Fi.transpose() * E;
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
      const int da = red_dim_[static_cast<std::size_t>(lm.red[static_cast<std::size_t>(j)])];
      const Eigen::Map<const Eigen::MatrixXd> Wtj(W + woff[static_cast<std::size_t>(j)], da, dp);
      Z[static_cast<std::size_t>(j)] = Vi * Wtj.transpose();
      Eigen::Map<Eigen::VectorXd>(g + red_off_[static_cast<std::size_t>(lm.red[static_cast<std::size_t>(j)])], da).noalias() -= Wtj * vb;
    }
    int pair = lm.pair_begin;
    for (int i = 0; i < n; ++i) {
      const int dai = red_dim_[static_cast<std::size_t>(lm.red[static_cast<std::size_t>(i)])];
      const Eigen::Map<const Eigen::MatrixXd> Wti(W + woff[static_cast<std::size_t>(i)], dai, dp);
      for (int j = i; j < n; ++j) {
        const BlockPos bp = pair_pos_[static_cast<std::size_t>(pair++)];
        const int daj = red_dim_[static_cast<std::size_t>(lm.red[static_cast<std::size_t>(j)])];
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
  double* W = w_.data() + lm.w_offset;
  std::fill(W, W + DP * lm.w_cols, 0.0);
  double* b = bp_.data() + (lm.col - nr_);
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
    Eigen::Map<Eigen::Matrix<double, DA, DP>>(W + DP * DA * s.local).noalias() +=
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
    Eigen::Map<Eigen::Matrix<double, DA, 1>>(g + red_off_[static_cast<std::size_t>(s.red)]).noalias() += F.transpose().lazyProduct(q);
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
      } else if (sf.red < sh.red) {
        const Eigen::Matrix<double, R, DA> T = M.lazyProduct(Fh);
        blk.noalias() -= Ff.transpose().lazyProduct(T);
      } else if (sf.red > sh.red) {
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

LinearSystem::SolveStatus LinearSystem::solve(double inverse_radius, Eigen::VectorXd* delta, double* model_cost_change,
                                              PhaseTimes* times, bool skip_degenerate_landmarks) {
  auto t0 = Clock::now();
  const int nt = pool_->size();
  for (int t = 0; t < nt; ++t) {
    S_thread_[static_cast<std::size_t>(t)].assign(static_cast<std::size_t>(s_size_), 0.0);
    g_thread_[static_cast<std::size_t>(t)].assign(static_cast<std::size_t>(nr_), 0.0);
  }
  std::fill(landmark_ok_.begin(), landmark_ok_.end(), 1);
  undamped_ = inverse_radius == 0.0;
  std::vector<double>& d_elim = d_elim_;
  d_elim.resize(static_cast<std::size_t>(ne_));
  for (int i = 0; i < ne_; ++i) d_elim[static_cast<std::size_t>(i)] = diag_[static_cast<std::size_t>(nr_ + i)] * inverse_radius;

  pool_->parallel_for(elim_.size(), [&](int t, std::size_t p) {
    double* S = S_thread_[static_cast<std::size_t>(t)].data();
    double* g = g_thread_[static_cast<std::size_t>(t)].data();
    const double* de = d_elim.data() + (elim_[p].col - nr_);
    bool ok;
    if (elim_[p].use_rank_path && elim_[p].kernel != kGeneric) {
      switch (elim_[p].kernel) {
        case kR2P3A9: ok = eliminate_landmark_rank<2, 3, 9>(static_cast<int>(p), S, g, de); break;
        case kR2P3A6: ok = eliminate_landmark_rank<2, 3, 6>(static_cast<int>(p), S, g, de); break;
        case kR2P1A6: ok = eliminate_landmark_rank<2, 1, 6>(static_cast<int>(p), S, g, de); break;
        default: ok = eliminate_landmark_rank<4, 3, 6>(static_cast<int>(p), S, g, de); break;
      }
      landmark_ok_[p] = ok;
      return;
    }
    switch (elim_[p].kernel) {
      case kR2P3A9: ok = eliminate_landmark<2, 3, 9>(static_cast<int>(p), S, g, de); break;
      case kR2P3A6: ok = eliminate_landmark<2, 3, 6>(static_cast<int>(p), S, g, de); break;
      case kR2P1A6: ok = eliminate_landmark<2, 1, 6>(static_cast<int>(p), S, g, de); break;
      case kR4P3A6: ok = eliminate_landmark<4, 3, 6>(static_cast<int>(p), S, g, de); break;
      default: ok = eliminate_landmark<0, 0, 0>(static_cast<int>(p), S, g, de); break;
    }
    landmark_ok_[p] = ok;
  });
  pool_->parallel_for(plain_factors_.size(), [&](int t, std::size_t k) {
    accumulate_factor(finfo_[static_cast<std::size_t>(plain_factors_[k])], S_thread_[static_cast<std::size_t>(t)].data(),
                      g_thread_[static_cast<std::size_t>(t)].data());
  });
  double* S = S_thread_[0].data();
  double* g = g_thread_[0].data();
  if (nt > 1) {
    // Reduce the per-thread copies in parallel over disjoint ranges of the value array.
    pool_->parallel_for(static_cast<std::size_t>(nt) * 64, [&](int, std::size_t chunk) {
      const std::int64_t n = s_size_;
      const std::int64_t b = n * static_cast<std::int64_t>(chunk) / (static_cast<std::int64_t>(nt) * 64);
      const std::int64_t e = n * static_cast<std::int64_t>(chunk + 1) / (static_cast<std::int64_t>(nt) * 64);
      for (int t = 1; t < nt; ++t) {
        const double* src = S_thread_[static_cast<std::size_t>(t)].data();
        for (std::int64_t i = b; i < e; ++i) S[i] += src[i];
      }
    });
    for (int t = 1; t < nt; ++t)
      for (int i = 0; i < nr_; ++i) g[i] += g_thread_[static_cast<std::size_t>(t)][static_cast<std::size_t>(i)];
  }
  if (times) times->schur_s += since(t0);
  // A landmark whose block is singular contributed nothing to S and g. In a step that is a failure;
  // for covariances and reduced systems it is left out (skip_degenerate_landmarks) and reported.
  if (!skip_degenerate_landmarks) {
    for (char ok : landmark_ok_) {
      if (!ok) return undamped_ ? SolveStatus::kRankDeficient : SolveStatus::kNotPositiveDefinite;
    }
  }
  if (capture_reduced_) {  // the undamped S and g, symmetric and dense, for reduced_normal_equations()
    schur_S_.setZero(nr_, nr_);
    for (int bcol = 0; bcol < static_cast<int>(red_var_.size()); ++bcol) {
      const int db = red_dim_[static_cast<std::size_t>(bcol)];
      for (const auto& [a, off] : col_blocks_[static_cast<std::size_t>(bcol)]) {
        const int da = red_dim_[static_cast<std::size_t>(a)];
        const Eigen::Map<const Eigen::MatrixXd> blk(S + off, da, db);
        schur_S_.block(red_off_[static_cast<std::size_t>(a)], red_off_[static_cast<std::size_t>(bcol)], da, db) = blk;
        if (a != bcol) schur_S_.block(red_off_[static_cast<std::size_t>(bcol)], red_off_[static_cast<std::size_t>(a)], db, da) = blk.transpose();
      }
    }
    schur_g_ = Eigen::Map<const Eigen::VectorXd>(g, nr_);
  }
  for (int a = 0; a < static_cast<int>(red_var_.size()); ++a) {
    const BlockPos bp = block(a, a);
    for (int i = 0; i < red_dim_[static_cast<std::size_t>(a)]; ++i) {
      S[bp.pos + static_cast<std::int64_t>(i) * bp.stride + i] += diag_[static_cast<std::size_t>(red_off_[static_cast<std::size_t>(a)] + i)] * inverse_radius;
    }
  }

  // Factorize and solve S dy = -g.
  Eigen::VectorXd y(nr_ + ne_);
  Eigen::VectorXd rhs = -Eigen::Map<Eigen::VectorXd>(g, nr_);
  SolveStatus status = SolveStatus::kOk;
  if (!factorize_and_solve(&rhs, times, &status)) return status;
  y.head(nr_) = rhs;

  // Back-substitute: dz_p = -Vinv (b_p + W_p dy).
  t0 = Clock::now();
  pool_->parallel_for(elim_.size(), [&](int, std::size_t p) {
    const Landmark& lm = elim_[p];
    const int dp = lm.dim;
    if (!landmark_ok_[p]) {  // skipped degenerate landmark: no step
      for (int i = 0; i < dp; ++i) y[lm.col + i] = 0.0;
      return;
    }
    double acc[kMaxLandmarkDim];
    const double* b = bp_.data() + (lm.col - nr_);
    for (int k = 0; k < dp; ++k) acc[k] = b[k];
    const double* Wt = w_.data() + lm.w_offset;
    for (int a : lm.red) {
      const int da = red_dim_[static_cast<std::size_t>(a)];
      const double* ya = y.data() + red_off_[static_cast<std::size_t>(a)];
      for (int k = 0; k < dp; ++k) {
        double sum = 0.0;
        for (int i = 0; i < da; ++i) sum += Wt[k * da + i] * ya[i];
        acc[k] += sum;
      }
      Wt += dp * da;
    }
    const double* Vi = vinv_.data() + vinv_off_[p];
    double* yp = y.data() + lm.col;
    for (int i = 0; i < dp; ++i) {
      double sum = 0.0;
      for (int k = 0; k < dp; ++k) sum += Vi[k * dp + i] * acc[k];
      yp[i] = -sum;
    }
  });
  if (!y.allFinite()) return SolveStatus::kNotPositiveDefinite;

  // Model decrease -(J y)'(r + J y / 2) with the stored (scaled) Jacobian.
  std::vector<PaddedSum> partial(static_cast<std::size_t>(nt));
  pool_->parallel_for(forder_.size(), [&](int t, std::size_t k0) {
    const FactorInfo& info = finfo_[static_cast<std::size_t>(forder_[k0])];
    double jy_small[16];
    thread_local std::vector<double> jy_large;
    double* jy = jy_small;
    if (info.rdim > 16) {
      jy_large.resize(static_cast<std::size_t>(info.rdim));
      jy = jy_large.data();
    }
    const int rd = info.rdim;
    std::fill(jy, jy + rd, 0.0);
    for (int k = 0; k < info.nslots; ++k) {
      const Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
      if (s.col < 0) continue;
      const double* J = jac_.data() + s.jac;
      for (int i = 0; i < rd; ++i) {
        double acc = 0.0;
        for (int c = 0; c < s.tdim; ++c) acc += J[i * s.tdim + c] * y[s.col + c];
        jy[i] += acc;
      }
    }
    const double* r = res_.data() + info.res;
    double m = 0.0;
    for (int i = 0; i < rd; ++i) m += jy[i] * (r[i] + 0.5 * jy[i]);
    partial[static_cast<std::size_t>(t)].v -= m;
  });
  double mc = 0.0;
  for (const PaddedSum& p : partial) mc += p.v;
  *model_cost_change = mc;
  delta->resize(nr_ + ne_);
  for (int i = 0; i < nr_ + ne_; ++i) (*delta)[i] = y[i] * scale_[static_cast<std::size_t>(i)];
  if (times) times->backsub_s += since(t0);
  return SolveStatus::kOk;
}

bool LinearSystem::factorize_and_solve(Eigen::VectorXd* rhs, PhaseTimes* times, SolveStatus* status) {
  const auto t0 = Clock::now();
  factorized_ = false;
  if (nr_ == 0) {
    factorized_ = true;
    return true;
  }
  double* S = S_thread_[0].data();
  double max_diag = 0.0;
  for (int a = 0; a < static_cast<int>(red_var_.size()); ++a) {
    const BlockPos bp = block(a, a);
    for (int i = 0; i < red_dim_[static_cast<std::size_t>(a)]; ++i) max_diag = std::max(max_diag, std::abs(S[bp.pos + static_cast<std::int64_t>(i) * bp.stride + i]));
  }
  assemble(S);
  if (backend_ == LinearSolverType::kDense) {
    Eigen::LLT<Eigen::Ref<Eigen::MatrixXd>, Eigen::Upper> llt(dense_S_);
    if (llt.info() != Eigen::Success) {
      *status = undamped_ ? SolveStatus::kRankDeficient : SolveStatus::kNotPositiveDefinite;
      if (times) times->factorize_s += since(t0);
      return false;
    }
    // Singular in all but round-off (gauge freedom without damping): the smallest pivot says so.
    const double min_pivot = dense_S_.diagonal().cwiseAbs2().minCoeff();
    if (undamped_ && !(min_pivot > 1e-13 * max_diag)) {
      *status = SolveStatus::kRankDeficient;
      if (times) times->factorize_s += since(t0);
      return false;
    }
    llt.solveInPlace(*rhs);
  } else {
    if (!cholmod_->factorize(csc_values_.data())) {
      *status = undamped_ ? SolveStatus::kRankDeficient : SolveStatus::kNotPositiveDefinite;
      if (times) times->factorize_s += since(t0);
      return false;
    }
    if (undamped_) {
      // cholmod_rcond is (min L_ii / max L_ii)^2 for LL': the same test as the dense pivot check.
      const double rc = cholmod_->rcond();
      if (!(rc > 1e-13)) {
        *status = SolveStatus::kRankDeficient;
        if (times) times->factorize_s += since(t0);
        return false;
      }
    }
    Eigen::MatrixXd B = *rhs;
    if (!cholmod_->solve(&B)) {
      *status = SolveStatus::kNotPositiveDefinite;
      return false;
    }
    *rhs = B.col(0);
  }
  factorized_ = true;
  if (times) times->factorize_s += since(t0);
  if (!rhs->allFinite()) {
    *status = undamped_ ? SolveStatus::kRankDeficient : SolveStatus::kNotPositiveDefinite;
    return false;
  }
  return true;
}

bool LinearSystem::solve_reduced(Eigen::MatrixXd* B) {
  if (!factorized_) return false;
  if (nr_ == 0) return true;
  if (backend_ == LinearSolverType::kDense) {
    // dense_S_ holds the factor in its upper triangle: S = U'U.
    dense_S_.transpose().triangularView<Eigen::Lower>().solveInPlace(*B);
    dense_S_.triangularView<Eigen::Upper>().solveInPlace(*B);
    return B->allFinite();
  }
  return cholmod_->solve(B) && B->allFinite();
}

void LinearSystem::retract(Values& values, const Eigen::VectorXd& delta) const {
  const int nv = values.size();
  for (VarId v = 0; v < nv; ++v) {
    const int c = var_col_[static_cast<std::size_t>(v)];
    if (c >= 0) values.retract(v, delta.data() + c);
  }
}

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
  const auto it = std::lower_bound(red_var_.begin(), red_var_.end(), v);
  return it != red_var_.end() && *it == v ? static_cast<int>(it - red_var_.begin()) : -1;
}

bool LinearSystem::joint_covariance_from_factorization(const std::vector<VarId>& vars, Eigen::MatrixXd* cov) {
  if (!factorized_ || !undamped_) return false;
  std::vector<int> blocks;
  int n = 0;
  for (VarId v : vars) {
    const int a = reduced_block_of_var(v);
    if (a < 0) return false;
    blocks.push_back(a);
    n += red_dim_[static_cast<std::size_t>(a)];
  }
  Eigen::MatrixXd B = Eigen::MatrixXd::Zero(nr_, n);
  int c = 0;
  for (int a : blocks) {
    for (int i = 0; i < red_dim_[static_cast<std::size_t>(a)]; ++i) B(red_off_[static_cast<std::size_t>(a)] + i, c + i) = 1.0;
    c += red_dim_[static_cast<std::size_t>(a)];
  }
  if (!solve_reduced(&B)) return false;
  // Rows of the selected blocks, then undo the Jacobi scale on both sides.
  Eigen::VectorXd s(n);
  Eigen::MatrixXd C(n, n);
  int r = 0;
  for (int a : blocks) {
    const int da = red_dim_[static_cast<std::size_t>(a)], off = red_off_[static_cast<std::size_t>(a)];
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
  order->assign(red_var_.begin(), red_var_.end());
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
    for (std::size_t a = 0; a < red_var_.size(); ++a)
      if (red_var_[a] == v) d = red_dim_[a];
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
  for (int a : lm.red) {
    const int da = red_dim_[static_cast<std::size_t>(a)];
    Zt.middleRows(red_off_[static_cast<std::size_t>(a)], da) =
        Eigen::Map<const Eigen::MatrixXd>(w_.data() + lm.w_offset + woff, da, dp) * Vi;
    woff += dp * da;
  }
  Eigen::MatrixXd X = Zt;
  if (!solve_reduced(&X)) return false;
  const Eigen::Map<const Eigen::VectorXd> s(scale_.data() + lm.col, dp);
  *cov = s.asDiagonal() * (Vi + Zt.transpose() * X) * s.asDiagonal();
  return cov->allFinite();
}

}  // namespace sulvio::solver
