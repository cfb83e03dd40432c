// LinearSystem: cost evaluation, linearization (whitening, robust loss), the damped solve and the
// retraction. The structure, the Schur kernels and the covariances are in linear_system_*.cpp.
#include "linear_system.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <limits>

#include "cholmod_backend.hpp"
#include "linear_system_detail.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio::solver {
using namespace detail;

namespace {
/// Factors ahead in the linearization whose objects are prefetched.
constexpr std::size_t kPrefetchAhead = 8;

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

double whiten_and_robustify(const FactorEntry& f, int rdim, double* r, double* const* J, const int* tdims, int nslots,
                            double* squared_norm = nullptr) {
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
  if (squared_norm) *squared_norm = sq;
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


const double* LinearSystem::linearized_residual(int factor, int* rdim, double* squared_norm) const {
  if (!linearized_ || linearized_weights_ != problem_.weights_version() || factor < 0 || static_cast<std::size_t>(factor) >= finfo_.size()) return nullptr;
  const FactorInfo& info = finfo_[static_cast<std::size_t>(factor)];
  if (info.nslots == 0) return nullptr;
  *rdim = info.rdim;
  *squared_norm = factor_sq_[static_cast<std::size_t>(position_of_[static_cast<std::size_t>(factor)])];
  return raw_res_.data() + info.res;
}

void LinearSystem::refresh_weight_cache() {
  const auto& factors = problem_.factors();
  sqrt2_.resize(4 * forder_.size());
  loss_of_.assign(forder_.size(), nullptr);
  for (std::size_t k = 0; k < forder_.size(); ++k) {
    if (fixed_lin_[k].shape == kLinGeneric) continue;
    const FactorEntry& f = factors[static_cast<std::size_t>(fixed_lin_[k].fi)];
    double* L = sqrt2_.data() + 4 * k;
    if (f.sqrt_info.size() > 0) {
      L[0] = f.sqrt_info(0, 0), L[1] = f.sqrt_info(1, 0), L[2] = f.sqrt_info(0, 1), L[3] = f.sqrt_info(1, 1);
    } else {
      L[0] = 1.0, L[1] = 0.0, L[2] = 0.0, L[3] = 1.0;
    }
    loss_of_[k] = f.loss.get();
  }
  weight_cache_version_ = problem_.weights_version();
  weight_cache_valid_ = true;
}

// What the generic path (whiten_and_robustify and the column loop below) does, with the sizes known,
// the weights read from the cache, and the Jacobian touched once: per column, whitening, Triggs'
// correction, the factor sqrt(rho') times the column's Jacobi scale, and the column statistics.
template <int R, int D0, int D1>
__attribute__((always_inline)) inline bool LinearSystem::linearize_fixed(std::size_t k, const Values& values, bool scale_now, double* cs, double* gr, double* cost) {
  static_assert(R == 2, "the cached whitening is 2x2");
  const FixedLin& x = fixed_lin_[k];
  const double* params[2] = {values.data(x.v0), values.data(x.v1)};
  double* J0 = jac_.data() + x.jac0;
  double* J1 = jac_.data() + x.jac1;
  double* J[2] = {J0, J1};
  double* r = res_.data() + x.res;
  if (!x.factor->evaluate(params, r, J)) return false;
  raw_res_[static_cast<std::size_t>(x.res)] = r[0];
  raw_res_[static_cast<std::size_t>(x.res) + 1] = r[1];
  const double* L = sqrt2_.data() + 4 * k;
  const double a = L[0], c = L[1], b = L[2], d = L[3];
  const double w0 = a * r[0] + b * r[1], w1 = c * r[0] + d * r[1];  // whitened residual
  const double sq = w0 * w0 + w1 * w1;
  factor_sq_[k] = sq;
  double jf = 1.0, ck = 0.0, rs = 1.0;  // Jacobian factor, correction alpha / sq, residual factor
  const Loss* loss = loss_of_[k];
  if (!loss) {
    *cost += 0.5 * sq;
  } else {
    double rho[3];
    loss->evaluate(sq, rho);
    // Exact shortcuts for inliers (rho' = 1, rho'' = 0): no square root or division on the path
    // every column waits for.
    jf = rho[1] == 1.0 ? 1.0 : std::sqrt(rho[1]);
    double alpha = 0.0;
    if (sq > 0.0 && rho[2] > 0.0) alpha = 1.0 - std::sqrt(1.0 + 2.0 * sq * rho[2] / rho[1]);
    ck = alpha != 0.0 ? alpha / sq : 0.0;
    rs = alpha != 0.0 ? jf / (1.0 - alpha) : jf;
    *cost += 0.5 * rho[0];
  }
  r[0] = w0 * rs;
  r[1] = w1 * rs;
  auto columns = [&](double* Jk, int col, int cols) {
    const double* sc = scale_.data() + col;
    for (int j = 0; j < cols; ++j) {
      const double x0 = Jk[j], x1 = Jk[cols + j];
      double v0 = a * x0 + b * x1, v1 = c * x0 + d * x1;
      if (ck != 0.0) {  // only where rho'' > 0 (not Huber, not least squares)
        const double rtj = w0 * v0 + w1 * v1;
        v0 -= ck * w0 * rtj;
        v1 -= ck * w1 * rtj;
      }
      const double f = scale_now ? jf * sc[j] : jf;
      v0 *= f;
      v1 *= f;
      Jk[j] = v0, Jk[cols + j] = v1;
      cs[col + j] += v0 * v0 + v1 * v1;
      gr[col + j] += v0 * r[0] + v1 * r[1];
    }
  };
  columns(J0, x.col0, D0);
  columns(J1, x.col1, D1);
  return true;
}

bool LinearSystem::linearize(const Values& values, double* cost, bool compute_scaling) {
  const auto& factors = problem_.factors();
  linearized_ = false;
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
  if (!weight_cache_valid_ || weight_cache_version_ != problem_.weights_version()) refresh_weight_cache();
  pool_->parallel_range(forder_.size(), [&](int t, std::size_t kb, std::size_t ke) {
    auto& cs = colsq[static_cast<std::size_t>(t)];
    auto& gr = grad[static_cast<std::size_t>(t)];
    cs.assign(static_cast<std::size_t>(ncols), 0.0), gr.assign(static_cast<std::size_t>(ncols), 0.0);
    double sum = 0.0;  // this thread's cost, published once
    for (std::size_t k0 = kb; k0 < ke; ++k0) {
      // The factors are separate heap objects in no useful order: fetch a few ahead of their turn.
      if (k0 + kPrefetchAhead < ke) {
        const char* ahead = reinterpret_cast<const char*>(fixed_lin_[k0 + kPrefetchAhead].factor);
        __builtin_prefetch(ahead);
        __builtin_prefetch(ahead + 64);
      }
      const int shape = fixed_lin_[k0].shape;
      if (shape != kLinGeneric) {
        const bool done = shape == kLinR2D6D3 ? linearize_fixed<2, 6, 3>(k0, values, scale_now, cs.data(), gr.data(), &sum)
                                              : linearize_fixed<2, 9, 3>(k0, values, scale_now, cs.data(), gr.data(), &sum);
        if (!done) {
          ok = false;
          return;
        }
        continue;
      }
      const std::size_t fi = static_cast<std::size_t>(forder_[k0]);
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
      std::copy(r, r + info.rdim, raw_res_.data() + info.res);
      sum += whiten_and_robustify(factors[fi], info.rdim, r, J, tdims, info.nslots, &factor_sq_[k0]);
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
    }
    partial[static_cast<std::size_t>(t)].v = sum;
  });
  double c = 0.0;
  for (const PaddedSum& p : partial) c += p.v;
  *cost = c;
  if (!ok || !std::isfinite(c)) return false;
  linearized_ = true;
  linearized_weights_ = problem_.weights_version();

  AlignedBuffer& n2 = colsq_;
  AlignedBuffer& g = grad_;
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
    auto scale_rows = [&](double* Jk, int col, int cols) {
      const double* sc = scale_.data() + col;
      for (int j = 0; j < cols; ++j) Jk[j] *= sc[j], Jk[cols + j] *= sc[j];
    };
    pool_->parallel_for(forder_.size(), [&](int, std::size_t k0) {
      const FixedLin& x = fixed_lin_[k0];
      if (x.shape != kLinGeneric) {  // two rows, two variables, the first of 6 or 9, the second of 3
        scale_rows(jac_.data() + x.jac0, x.col0, x.shape == kLinR2D6D3 ? 6 : 9);
        scale_rows(jac_.data() + x.jac1, x.col1, 3);
        return;
      }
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

void LinearSystem::swap_linearization() {
  res_.swap(spare_.res);
  jac_.swap(spare_.jac);
  raw_res_.swap(spare_.raw_res);
  factor_sq_.swap(spare_.factor_sq);
  diag_.swap(spare_.diag);
  grad_.swap(spare_.grad);
  std::swap(gradient_max_norm_, spare_.gradient_max_norm);
  std::swap(linearized_, spare_.linearized);
  std::swap(linearized_weights_, spare_.weights);
}

bool LinearSystem::linearize_candidate(const Values& values, double* cost) {
  // Sizes follow the current structure (a rebuild resizes only the current buffers).
  spare_.res.resize(res_.size());
  spare_.jac.resize(jac_.size());
  spare_.raw_res.resize(raw_res_.size());
  spare_.factor_sq.resize(factor_sq_.size());
  spare_.diag.resize(diag_.size());
  spare_.grad.resize(grad_.size());
  swap_linearization();
  const bool ok = linearize(values, cost, /*compute_scaling=*/false);
  swap_linearization();
  return ok;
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
  AlignedBuffer& d_elim = d_elim_;
  d_elim.resize(static_cast<std::size_t>(ne_));
  for (int i = 0; i < ne_; ++i) d_elim[static_cast<std::size_t>(i)] = diag_[static_cast<std::size_t>(nr_ + i)] * inverse_radius;

  pool_->parallel_for(elim_.size(), [&](int t, std::size_t p) {
    double* S = S_thread_[static_cast<std::size_t>(t)].data();
    double* g = g_thread_[static_cast<std::size_t>(t)].data();
    const double* de = d_elim.data() + (elim_[p].col - nr_);
    bool ok;
    if (elim_[p].streamed) {
      landmark_ok_[p] = eliminate_landmark_streamed(static_cast<int>(p), S, g, de);
      return;
    }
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
    for (int bcol = 0; bcol < static_cast<int>(reduced_var_.size()); ++bcol) {
      const int db = reduced_dim_[static_cast<std::size_t>(bcol)];
      for (const auto& [a, off] : col_blocks_[static_cast<std::size_t>(bcol)]) {
        const int da = reduced_dim_[static_cast<std::size_t>(a)];
        const Eigen::Map<const Eigen::MatrixXd, 0, Eigen::OuterStride<>> blk(S + off, da, db, Eigen::OuterStride<>(padded_rows(da)));
        auto dst = schur_S_.block(reduced_offset_[static_cast<std::size_t>(a)], reduced_offset_[static_cast<std::size_t>(bcol)], da, db);
        if (a != bcol) {
          dst = blk;
          schur_S_.block(reduced_offset_[static_cast<std::size_t>(bcol)], reduced_offset_[static_cast<std::size_t>(a)], db, da) = blk.transpose();
        } else {
          dst = blk.selfadjointView<Eigen::Upper>();  // diagonal blocks hold their upper triangle only (accumulate_factor)
        }
      }
    }
    schur_g_ = Eigen::Map<const Eigen::VectorXd>(g, nr_);
  }
  for (int a = 0; a < static_cast<int>(reduced_var_.size()); ++a) {
    const BlockPos bp = block(a, a);
    for (int i = 0; i < reduced_dim_[static_cast<std::size_t>(a)]; ++i) {
      S[bp.pos + static_cast<std::int64_t>(i) * bp.stride + i] += diag_[static_cast<std::size_t>(reduced_offset_[static_cast<std::size_t>(a)] + i)] * inverse_radius;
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
    if (lm.streamed) {  // the same with the sizes known (point 3, pose blocks 6)
      Eigen::Vector3d acc = Eigen::Map<const Eigen::Vector3d>(landmark_rhs_.data() + (lm.col - nr_));
      const double* Wt = landmark_w_.data() + lm.w_offset;
      for (int a : lm.reduced_blocks) {
        acc.noalias() += Eigen::Map<const Eigen::Matrix<double, 6, 3>>(Wt).transpose() *
                         Eigen::Map<const Eigen::Matrix<double, 6, 1>>(y.data() + reduced_offset_[static_cast<std::size_t>(a)]);
        Wt += 6 * 3;
      }
      Eigen::Map<Eigen::Vector3d>(y.data() + lm.col).noalias() = -(Eigen::Map<const Eigen::Matrix3d>(vinv_.data() + vinv_off_[p]) * acc);
      return;
    }
    double acc[kMaxLandmarkDim];
    const double* b = landmark_rhs_.data() + (lm.col - nr_);
    for (int k = 0; k < dp; ++k) acc[k] = b[k];
    const double* Wt = landmark_w_.data() + lm.w_offset;
    for (int a : lm.reduced_blocks) {
      const int da = reduced_dim_[static_cast<std::size_t>(a)];
      const double* ya = y.data() + reduced_offset_[static_cast<std::size_t>(a)];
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

  // Model decrease (-g'y + y'Dy/radius) / 2 (see the header).
  double gy = 0.0, ydy = 0.0;
  for (int i = 0; i < nr_ + ne_; ++i) {
    gy += grad_[static_cast<std::size_t>(i)] * y[i];
    ydy += diag_[static_cast<std::size_t>(i)] * y[i] * y[i];
  }
  *model_cost_change = 0.5 * (ydy * inverse_radius - gy);
  // The identity holds for the full system only: with a degenerate landmark left out (covariance
  // paths) there is no model decrease to report.
  if (std::find(landmark_ok_.begin(), landmark_ok_.end(), 0) != landmark_ok_.end()) *model_cost_change = std::numeric_limits<double>::quiet_NaN();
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
  for (int a = 0; a < static_cast<int>(reduced_var_.size()); ++a) {
    const BlockPos bp = block(a, a);
    for (int i = 0; i < reduced_dim_[static_cast<std::size_t>(a)]; ++i) max_diag = std::max(max_diag, std::abs(S[bp.pos + static_cast<std::int64_t>(i) * bp.stride + i]));
  }
  assemble(S);
  if (backend_ == LinearSolverType::kDense) {
    if (!cholesky_lower_in_place(dense_S_)) {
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
    dense_S_.triangularView<Eigen::Lower>().solveInPlace(*rhs);
    dense_S_.transpose().triangularView<Eigen::Upper>().solveInPlace(*rhs);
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
    // dense_S_ holds the factor in its lower triangle: S = LL'.
    dense_S_.triangularView<Eigen::Lower>().solveInPlace(*B);
    dense_S_.transpose().triangularView<Eigen::Upper>().solveInPlace(*B);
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

}  // namespace sulvio::solver
