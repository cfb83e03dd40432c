// LinearSystem: structure analysis (columns, slots, landmarks and their kernels, the reduced
// system's block pattern) and the assembly of the reduced matrix.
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

LinearSystem::LinearSystem(const Problem& problem, const Values& values, const SolverOptions& options, ThreadPool* pool)
    : problem_(problem), options_(options) {
  if (!pool) own_pool_ = std::make_unique<ThreadPool>(options.num_threads);
  pool_ = pool ? pool : own_pool_.get();
  rebuild(values);
}

int LinearSystem::streamed_landmarks() const {
  return static_cast<int>(std::count_if(elim_.begin(), elim_.end(), [](const Landmark& lm) { return lm.streamed; }));
}

void LinearSystem::rebuild(const Values& values) {
  const Problem& problem = problem_;
  const SolverOptions& options = options_;
  const auto& factors = problem.factors();
  const int nv = values.size();
  // Start from empty structure; the large numeric buffers below keep their capacity (assign), so a
  // window re-solved with a new structure does not fault in fresh pages every time.
  nr_ = ne_ = 0;
  reduced_var_.clear(), reduced_offset_.clear(), reduced_dim_.clear();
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
    reduced_var_.push_back(v);
    reduced_offset_.push_back(nr_);
    reduced_dim_.push_back(values.tangent_dim(v));
    var_col_[static_cast<std::size_t>(v)] = nr_;
    nr_ += values.tangent_dim(v);
  }
  std::vector<int> var_reduced_block(static_cast<std::size_t>(nv), -1);
  for (std::size_t k = 0; k < reduced_var_.size(); ++k) var_reduced_block[static_cast<std::size_t>(reduced_var_[k])] = static_cast<int>(k);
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

  finfo_.reserve(factors.size());
  slots_.reserve(2 * factors.size());
  // 3. Slots, residual and Jacobian storage. Each landmark's factor ids and the reduced slots they
  // have are counted first, so that they go into two flat arrays.
  std::vector<int> lm_begin(elim_.size() + 1, 0), lm_slot_begin(elim_.size() + 1, 0);
  for (const auto& f : factors) {
    if (!f.active()) continue;
    int l = -1, reduced = 0;
    for (VarId v : f.vars) {
      if (var_elim_[static_cast<std::size_t>(v)] >= 0) l = var_elim_[static_cast<std::size_t>(v)];
      reduced += var_reduced_block[static_cast<std::size_t>(v)] >= 0;
    }
    if (l >= 0) ++lm_begin[static_cast<std::size_t>(l) + 1], lm_slot_begin[static_cast<std::size_t>(l) + 1] += reduced;
  }
  for (std::size_t l = 0; l < elim_.size(); ++l) lm_begin[l + 1] += lm_begin[l], lm_slot_begin[l + 1] += lm_slot_begin[l];
  lm_factor_store_.assign(static_cast<std::size_t>(lm_begin.back()), 0);
  lm_block_store_.assign(static_cast<std::size_t>(lm_slot_begin.back()), 0);
  std::vector<int> lm_fill(lm_begin.begin(), lm_begin.end() - 1);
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
      s.reduced_block = var_reduced_block[static_cast<std::size_t>(v)];
      s.position_in_landmark = -1;
      s.jac = static_cast<int>(jac_size);
      if (s.col >= 0) jac_size += info.rdim * s.tdim;
      if (var_elim_[static_cast<std::size_t>(v)] >= 0) {
        info.elim_slot = static_cast<int>(slots_.size());
        lm_factor_store_[static_cast<std::size_t>(lm_fill[static_cast<std::size_t>(var_elim_[static_cast<std::size_t>(v)])]++)] = static_cast<int>(fi);
      }
      slots_.push_back(s);
    }
    res_size += info.rdim;
    if (info.elim_slot < 0) plain_factors_.push_back(static_cast<int>(fi));
    finfo_.push_back(info);
  }
  SULVIO_ASSERT(jac_size < (std::int64_t(1) << 31), "problem too large for 32-bit Jacobian offsets");
  res_.assign(static_cast<std::size_t>(res_size), 0.0);
  raw_res_.assign(static_cast<std::size_t>(res_size), 0.0);
  factor_sq_.assign(finfo_.size(), 0.0);
  linearized_ = false;
  spare_.linearized = false;
  jac_.assign(static_cast<std::size_t>(jac_size), 0.0);

  for (std::size_t l = 0; l < elim_.size(); ++l)
    elim_[l].factors = std::span<int>(lm_factor_store_.data() + lm_begin[l], static_cast<std::size_t>(lm_begin[l + 1] - lm_begin[l]));
  // Fixed-size linearization shapes (FactorInfo::shape).
  for (FactorInfo& info : finfo_) {
    info.shape = kLinGeneric;
    if (info.rdim != 2 || info.nslots != 2) continue;
    const Slot& s0 = slots_[static_cast<std::size_t>(info.slot_begin)];
    const Slot& s1 = slots_[static_cast<std::size_t>(info.slot_begin + 1)];
    if (s0.col < 0 || s1.col < 0 || s1.tdim != 3) continue;
    if (s0.tdim == 6) info.shape = kLinR2D6D3;
    if (s0.tdim == 9) info.shape = kLinR2D9D3;
  }

  // 4. Landmarks: reduced blocks they see, local indices, W storage, kernel choice.
  std::int64_t w_size = 0;
  int vinv_size = 0;
  for (std::size_t l = 0; l < elim_.size(); ++l) {
    Landmark& lm = elim_[l];
    int* blocks = lm_block_store_.data() + lm_slot_begin[l];
    int nblocks = 0;
    for (int fi : lm.factors) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      for (int k = 0; k < info.nslots; ++k) {
        const Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
        if (s.reduced_block >= 0) blocks[nblocks++] = s.reduced_block;
      }
    }
    std::sort(blocks, blocks + nblocks);
    lm.reduced_blocks = std::span<int>(blocks, static_cast<std::size_t>(std::unique(blocks, blocks + nblocks) - blocks));
    lm.w_cols = 0;
    int da_common = lm.reduced_blocks.empty() ? 0 : reduced_dim_[static_cast<std::size_t>(lm.reduced_blocks[0])];
    for (int a : lm.reduced_blocks) {
      lm.w_cols += reduced_dim_[static_cast<std::size_t>(a)];
      if (reduced_dim_[static_cast<std::size_t>(a)] != da_common) da_common = -1;
    }
    int r_common = lm.factors.empty() ? 0 : finfo_[static_cast<std::size_t>(lm.factors[0])].rdim;
    for (int fi : lm.factors) {
      FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      if (info.rdim != r_common) r_common = -1;
      for (int k = 0; k < info.nslots; ++k) {
        Slot& s = slots_[static_cast<std::size_t>(info.slot_begin + k)];
        if (s.reduced_block >= 0) s.position_in_landmark = static_cast<int>(std::lower_bound(lm.reduced_blocks.begin(), lm.reduced_blocks.end(), s.reduced_block) - lm.reduced_blocks.begin());
      }
    }
    lm.kernel = (da_common > 0 && r_common > 0) ? kernel_for(r_common, lm.dim, da_common) : kGeneric;
    lm.use_rank_path = true;
    for (int fi : lm.factors) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
      int reduced = 0;
      for (int k = 0; k < info.nslots; ++k) reduced += slots_[static_cast<std::size_t>(info.slot_begin + k)].reduced_block >= 0;
      if (reduced != 1) lm.use_rank_path = false;
    }
    if (lm.use_rank_path && lm.kernel != kGeneric) {
      // The rank-R form pays per factor pair, the W form per block pair (plus F'F per factor): pick the
      // cheaper in multiply-adds. BAL (one factor per block) takes rank-R; tracks with several factors
      // per block (stereo: two) take W unless the blocks are large.
      const double nf = static_cast<double>(lm.factors.size()), nb = static_cast<double>(lm.reduced_blocks.size());
      const double R = r_common, P = lm.dim, A = da_common;
      const double rank_cost = nf * (nf + 1) / 2 * (R * R * P + R * R * A + R * A * A) + nf * (R * P * P + A * R + A * R * P);
      const double w_cost = nb * (nb + 1) / 2 * (A * P * A) + nf * (A * A * R + A * R * P);
      lm.use_rank_path = rank_cost < w_cost;
    }
    // The streamed kernel: every factor a 2-row reprojection with the pose reduced and this point.
    lm.streamed = lm.kernel == kR2P3A6 && !lm.use_rank_path && !lm.reduced_blocks.empty() &&
                  static_cast<int>(lm.reduced_blocks.size()) <= kMaxStreamedBlocks;
    for (std::size_t f = 0; f < lm.factors.size() && lm.streamed; ++f) {
      const FactorInfo& info = finfo_[static_cast<std::size_t>(lm.factors[f])];
      lm.streamed = info.shape == kLinR2D6D3 && info.elim_slot == info.slot_begin + 1 &&
                    slots_[static_cast<std::size_t>(info.slot_begin)].reduced_block >= 0;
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
  landmark_w_.assign(static_cast<std::size_t>(w_size), 0.0);
  vinv_.assign(static_cast<std::size_t>(vinv_size), 0.0);
  landmark_rhs_.assign(static_cast<std::size_t>(ne_), 0.0);
  landmark_ok_.assign(elim_.size(), 1);

  // 5. Block pattern of the reduced system: pairs within factors and within landmarks.
  const int nb = static_cast<int>(reduced_var_.size());
  std::vector<std::vector<int>> col_rows(static_cast<std::size_t>(nb));
  // Few blocks (a window): a bitmap keeps each pair once; many (BAL): sort and unique below.
  std::vector<char> seen(nb <= kMaxBlockTable ? static_cast<std::size_t>(nb) * static_cast<std::size_t>(nb) : 0, 0);
  auto add_pair = [&](int a, int b) {  // a < b
    if (!seen.empty()) {
      char& s_ab = seen[static_cast<std::size_t>(a) * static_cast<std::size_t>(nb) + static_cast<std::size_t>(b)];
      if (s_ab) return;
      s_ab = 1;
    }
    col_rows[static_cast<std::size_t>(b)].push_back(a);
  };
  for (int a = 0; a < nb; ++a) col_rows[static_cast<std::size_t>(a)].push_back(a);
  for (const FactorInfo& info : finfo_) {
    for (int i = 0; i < info.nslots; ++i) {
      const int a = slots_[static_cast<std::size_t>(info.slot_begin + i)].reduced_block;
      if (a < 0) continue;
      for (int j = 0; j < info.nslots; ++j) {
        const int b = slots_[static_cast<std::size_t>(info.slot_begin + j)].reduced_block;
        if (b >= 0 && a < b) add_pair(a, b);
      }
    }
  }
  for (const auto& lm : elim_) {
    for (std::size_t i = 0; i < lm.reduced_blocks.size(); ++i)
      for (std::size_t j = i + 1; j < lm.reduced_blocks.size(); ++j) add_pair(lm.reduced_blocks[i], lm.reduced_blocks[j]);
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
      s_size_ += static_cast<std::int64_t>(padded_rows(reduced_dim_[static_cast<std::size_t>(a)])) * reduced_dim_[static_cast<std::size_t>(b)];
      rowoff += reduced_dim_[static_cast<std::size_t>(a)];
    }
  }
  block_table_.clear();
  if (nb <= kMaxBlockTable) {
    block_table_.assign(static_cast<std::size_t>(nb) * static_cast<std::size_t>(nb), -1);
    for (int b = 0; b < nb; ++b)
      for (const auto& [a, off] : col_blocks_[static_cast<std::size_t>(b)]) block_table_[static_cast<std::size_t>(a) * static_cast<std::size_t>(nb) + static_cast<std::size_t>(b)] = off;
  }
  std::size_t pattern_blocks = 0;
  for (const auto& c : col_blocks_) pattern_blocks += c.size();
  dense_pattern_full_ = pattern_blocks == static_cast<std::size_t>(nb) * static_cast<std::size_t>(nb + 1) / 2;
  if (backend_ == LinearSolverType::kCholmod) {
    rowind_.clear();
    colptr_.assign(static_cast<std::size_t>(nr_) + 1, 0);
    std::int64_t nnz = 0;
    for (int b = 0; b < nb; ++b) {
      int stride = 0;
      for (int a : col_rows[static_cast<std::size_t>(b)]) stride += reduced_dim_[static_cast<std::size_t>(a)];
      for (int j = 0; j < reduced_dim_[static_cast<std::size_t>(b)]; ++j) {
        colptr_[static_cast<std::size_t>(reduced_offset_[static_cast<std::size_t>(b)] + j)] = static_cast<int>(nnz);
        for (int a : col_rows[static_cast<std::size_t>(b)])
          for (int i = 0; i < reduced_dim_[static_cast<std::size_t>(a)]; ++i) rowind_.push_back(reduced_offset_[static_cast<std::size_t>(a)] + i);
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

  // 6. Positions of every block pair the accumulation touches (the streamed kernel needs none per
  // factor, only its landmark's).
  for (FactorInfo& info : finfo_) {
    info.pair_begin = static_cast<int>(pair_pos_.size());
    if (info.elim_slot >= 0 &&
        elim_[static_cast<std::size_t>(var_elim_[static_cast<std::size_t>(slots_[static_cast<std::size_t>(info.elim_slot)].var)])].streamed) {
      info.pair_begin = -1;
      continue;
    }
    for (int i = 0; i < info.nslots; ++i) {
      const int a = slots_[static_cast<std::size_t>(info.slot_begin + i)].reduced_block;
      if (a < 0) continue;
      for (int j = i; j < info.nslots; ++j) {
        const int b = slots_[static_cast<std::size_t>(info.slot_begin + j)].reduced_block;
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
    for (std::size_t i = 0; i < lm.reduced_blocks.size(); ++i)
      for (std::size_t j = i; j < lm.reduced_blocks.size(); ++j) pair_pos_.push_back(block(lm.reduced_blocks[i], lm.reduced_blocks[j]));
  }

  weight_cache_valid_ = false;
  position_of_.assign(finfo_.size(), -1);
  for (std::size_t k = 0; k < forder_.size(); ++k) position_of_[static_cast<std::size_t>(forder_[k])] = static_cast<int>(k);
  fixed_lin_.assign(forder_.size(), FixedLin{});
  for (std::size_t k = 0; k < forder_.size(); ++k) {
    const int fi = forder_[k];
    const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
    FixedLin& x = fixed_lin_[k];
    x.factor = problem_.factors()[static_cast<std::size_t>(fi)].factor.get();
    x.fi = fi;
    x.shape = info.shape;
    if (info.shape == kLinGeneric) continue;
    const Slot& s0 = slots_[static_cast<std::size_t>(info.slot_begin)];
    const Slot& s1 = slots_[static_cast<std::size_t>(info.slot_begin + 1)];
    x.v0 = s0.var, x.v1 = s1.var;
    x.col0 = s0.col, x.col1 = s1.col, x.jac0 = s0.jac, x.jac1 = s1.jac;
    x.res = info.res;
    x.local0 = s0.position_in_landmark;
    // The streamed kernel reads the pose rows 8 wide, into the point's rows that follow them.
    SULVIO_ASSERT(x.jac1 == x.jac0 + 2 * s0.tdim, "a fixed-shape factor's Jacobian blocks must be adjacent");
  }
  {
    std::size_t pos = 0;
    for (Landmark& lm : elim_) {
      lm.first_pos = static_cast<int>(pos);
      pos += lm.factors.size();
    }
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
    const int r = slots_[static_cast<std::size_t>(info.slot_begin + k)].reduced_block;
    if (r >= 0) return r;
  }
  return -1;
}

int LinearSystem::reduced_slot_of(int fi) const {
  const FactorInfo& info = finfo_[static_cast<std::size_t>(fi)];
  for (int k = 0; k < info.nslots; ++k)
    if (slots_[static_cast<std::size_t>(info.slot_begin + k)].reduced_block >= 0) return info.slot_begin + k;
  return -1;
}

LinearSystem::BlockPos LinearSystem::block(int a, int b) const {
  if (!block_table_.empty()) {
    const std::int64_t pos = block_table_[static_cast<std::size_t>(a) * reduced_var_.size() + static_cast<std::size_t>(b)];
    SULVIO_ASSERT(pos >= 0, "block not in the reduced pattern");
    return {pos, padded_rows(reduced_dim_[static_cast<std::size_t>(a)])};
  }
  const auto& blocks = col_blocks_[static_cast<std::size_t>(b)];
  const auto it = std::lower_bound(blocks.begin(), blocks.end(), std::make_pair(a, std::int64_t(-1)));
  SULVIO_ASSERT(it != blocks.end() && it->first == a, "block not in the reduced pattern");
  return {it->second, padded_rows(reduced_dim_[static_cast<std::size_t>(a)])};
}

void LinearSystem::assemble(const double* S) {
  const int nb = static_cast<int>(reduced_var_.size());
  if (backend_ == LinearSolverType::kDense) {
    // The lower triangle, block (a, b) transposed into (b, a). Where the block pattern leaves blocks
    // out, zeros first (they also clear the fill of the previous factor); the upper triangle is never
    // read.
    if (dense_S_.rows() != nr_ || !dense_pattern_full_) dense_S_.setZero(nr_, nr_);
    for (int b = 0; b < nb; ++b) {
      const int db = reduced_dim_[static_cast<std::size_t>(b)];
      for (const auto& [a, off] : col_blocks_[static_cast<std::size_t>(b)]) {
        const int da = reduced_dim_[static_cast<std::size_t>(a)];
        dense_S_.block(reduced_offset_[static_cast<std::size_t>(b)], reduced_offset_[static_cast<std::size_t>(a)], db, da) =
            Eigen::Map<const Eigen::MatrixXd, 0, Eigen::OuterStride<>>(S + off, da, db, Eigen::OuterStride<>(padded_rows(da))).transpose();
      }
    }
    return;
  }
  for (int b = 0; b < nb; ++b) {
    const int db = reduced_dim_[static_cast<std::size_t>(b)];
    const auto& blocks = col_blocks_[static_cast<std::size_t>(b)];
    for (std::size_t k = 0; k < blocks.size(); ++k) {
      const int a = blocks[k].first;
      const int da = reduced_dim_[static_cast<std::size_t>(a)];
      const double* src = S + blocks[k].second;
      for (int j = 0; j < db; ++j) {
        double* dst = csc_values_.data() + colptr_[static_cast<std::size_t>(reduced_offset_[static_cast<std::size_t>(b)] + j)] +
                      col_rowoff_[static_cast<std::size_t>(b)][k];
        for (int i = 0; i < da; ++i) dst[i] = src[j * padded_rows(da) + i];
      }
    }
  }
}

// --- evaluation ------------------------------------------------------------------------------------

}  // namespace sulvio::solver
