#include "sulvio/factors/marginalization.hpp"

#include <Eigen/Eigenvalues>

#include "sulvio/core/assert.hpp"

namespace sulvio {

MarginalPrior::MarginalPrior(std::vector<MarginalizationVariable> kept, Eigen::MatrixXd J, Eigen::VectorXd r0)
    : kept_(std::move(kept)), J_(std::move(J)), r0_(std::move(r0)) {
  int off = 0;
  for (const auto& v : kept_) {
    offset_.push_back(off);
    off += v.tangent_dim();
  }
  SULVIO_ASSERT(J_.cols() == off && J_.rows() == r0_.size(), "marginal prior dimensions mismatch");
}

bool MarginalPrior::evaluate(const double* const* params, double* residual, double* const* jacobians) const {
  Eigen::VectorXd d(J_.cols());
  std::vector<Mat6> jr_inv(kept_.size());
  for (std::size_t i = 0; i < kept_.size(); ++i) {
    const auto& v = kept_[i];
    if (v.kind == VarKind::kSE3) {
      d.segment<6>(offset_[i]) = load_se3(params[i]).minus(load_se3(v.x0.data()), jacobians ? &jr_inv[i] : nullptr);
    } else {
      for (int k = 0; k < v.tangent_dim(); ++k) d[offset_[i] + k] = params[i][k] - v.x0[static_cast<std::size_t>(k)];
    }
  }
  Eigen::Map<Eigen::VectorXd> r(residual, r0_.size());
  r = r0_ + J_ * d;
  if (jacobians) {
    for (std::size_t i = 0; i < kept_.size(); ++i) {
      if (!jacobians[i]) continue;
      const int td = kept_[i].tangent_dim();
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Ji(jacobians[i], J_.rows(), td);
      if (kept_[i].kind == VarKind::kSE3) {
        Ji = J_.middleCols(offset_[i], 6) * jr_inv[i];
      } else {
        Ji = J_.middleCols(offset_[i], td);
      }
    }
  }
  return r.allFinite();
}

void linearize_dense(const std::vector<MarginalizationVariable>& vars, const std::vector<MarginalizationFactor>& factors,
                     Eigen::MatrixXd* H_out, Eigen::VectorXd* b_out, bool* ok) {
  std::vector<int> off(vars.size() + 1, 0);
  for (std::size_t i = 0; i < vars.size(); ++i) off[i + 1] = off[i] + vars[i].tangent_dim();
  const int n = off.back();
  Eigen::MatrixXd& H = *H_out;
  Eigen::VectorXd& b = *b_out;
  H.setZero(n, n);
  b.setZero(n);
  *ok = true;
  for (const auto& f : factors) {
    const int rd = f.factor->residual_dim();
    std::vector<const double*> params;
    std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jac;
    std::vector<double*> jp;
    for (std::size_t k = 0; k < f.vars.size(); ++k) {
      const auto& v = vars[static_cast<std::size_t>(f.vars[k])];
      SULVIO_ASSERT(f.factor->tangent_dim(static_cast<int>(k)) == v.tangent_dim(), "factor tangent dimension mismatch");
      params.push_back(v.x0.data());
      jac.emplace_back(rd, v.tangent_dim());
    }
    for (auto& j : jac) jp.push_back(j.data());
    Eigen::VectorXd r(rd);
    if (!f.factor->evaluate(params.data(), r.data(), jp.data())) {
      *ok = false;
      return;
    }
    // Whitened blocks, accumulated block by block (a factor touches few of the variables).
    std::vector<Eigen::MatrixXd> Jw(f.vars.size());
    for (std::size_t k = 0; k < f.vars.size(); ++k) Jw[k] = f.sqrt_info.size() > 0 ? Eigen::MatrixXd(f.sqrt_info * jac[k]) : Eigen::MatrixXd(jac[k]);
    if (f.sqrt_info.size() > 0) r = f.sqrt_info * r;
    for (std::size_t k = 0; k < f.vars.size(); ++k) {
      const int ck = off[static_cast<std::size_t>(f.vars[k])];
      b.segment(ck, Jw[k].cols()).noalias() += Jw[k].transpose() * r;
      for (std::size_t l = 0; l < f.vars.size(); ++l) {
        const int cl = off[static_cast<std::size_t>(f.vars[l])];
        H.block(ck, cl, Jw[k].cols(), Jw[l].cols()).noalias() += Jw[k].transpose() * Jw[l];
      }
    }
  }
}

std::shared_ptr<MarginalPrior> marginalize(const std::vector<MarginalizationVariable>& vars,
                                           const std::vector<MarginalizationFactor>& factors, std::vector<int>* kept_index,
                                           double eigen_threshold) {
  Eigen::MatrixXd H;
  Eigen::VectorXd b;
  bool ok = false;
  linearize_dense(vars, factors, &H, &b, &ok);
  if (!ok) return nullptr;
  return marginalize_information(vars, H, b, kept_index, eigen_threshold);
}

std::shared_ptr<MarginalPrior> marginalize_information(const std::vector<MarginalizationVariable>& vars, const Eigen::MatrixXd& H_in,
                                                       const Eigen::VectorXd& b_in, std::vector<int>* kept_index,
                                                       double eigen_threshold) {
  // Columns: marginalized variables first, then kept ones, each in list order.
  std::vector<int> col(vars.size(), -1), off(vars.size(), 0);
  int nm = 0, n = 0;
  for (std::size_t i = 0, o = 0; i < vars.size(); ++i) off[i] = static_cast<int>(o), o += static_cast<std::size_t>(vars[i].tangent_dim());
  for (int pass = 0; pass < 2; ++pass) {
    for (std::size_t i = 0; i < vars.size(); ++i) {
      if (vars[i].marginalize == (pass == 0)) {
        col[i] = n;
        n += vars[i].tangent_dim();
      }
    }
    if (pass == 0) nm = n;
  }
  SULVIO_ASSERT(H_in.rows() == n && H_in.cols() == n && b_in.size() == n, "information size does not match the variables");
  const int nk = n - nm;
  if (nk == 0) return nullptr;
  // Permute the list-ordered information into [marginalized; kept].
  std::vector<int> perm(static_cast<std::size_t>(n));
  for (std::size_t i = 0; i < vars.size(); ++i)
    for (int k = 0; k < vars[i].tangent_dim(); ++k) perm[static_cast<std::size_t>(col[i] + k)] = off[i] + k;
  Eigen::MatrixXd H(n, n);
  Eigen::VectorXd b(n);
  for (int r = 0; r < n; ++r) {
    b[r] = b_in[perm[static_cast<std::size_t>(r)]];
    for (int c = 0; c < n; ++c) H(r, c) = H_in(perm[static_cast<std::size_t>(r)], perm[static_cast<std::size_t>(c)]);
  }
  // Eigen-decompositions are taken after Jacobi scaling (unit diagonal): the blocks mix units whose
  // information differs by 1e6 and more (biases against pixels), and a threshold relative to the
  // largest eigenvalue of the unscaled matrix would be meaningless.
  auto jacobi = [](const Eigen::MatrixXd& A) {
    Eigen::VectorXd d = A.diagonal();
    for (int i = 0; i < d.size(); ++i) d[i] = d[i] > 0.0 ? 1.0 / std::sqrt(d[i]) : 1.0;
    return d;
  };
  // Schur complement of the marginalized block (pseudo-inverse, so that a marginalized variable
  // without information does not poison the prior).
  Eigen::MatrixXd Hs = H.bottomRightCorner(nk, nk);
  Eigen::VectorXd bs = b.tail(nk);
  if (nm > 0) {
    const Eigen::VectorXd dm = jacobi(H.topLeftCorner(nm, nm));
    const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> em(dm.asDiagonal() * H.topLeftCorner(nm, nm) * dm.asDiagonal());
    const Eigen::VectorXd lm = em.eigenvalues();
    Eigen::VectorXd inv = Eigen::VectorXd::Zero(nm);
    for (int i = 0; i < nm; ++i)
      if (lm[i] > eigen_threshold * std::max(lm.maxCoeff(), 1e-300)) inv[i] = 1.0 / lm[i];
    const Eigen::MatrixXd Hmm_inv = dm.asDiagonal() * em.eigenvectors() * inv.asDiagonal() * em.eigenvectors().transpose() * dm.asDiagonal();
    const Eigen::MatrixXd Hkm = H.bottomLeftCorner(nk, nm);
    Hs.noalias() -= Hkm * Hmm_inv * Hkm.transpose();
    bs.noalias() -= Hkm * Hmm_inv * b.head(nm);
  }
  // Square-root form of the scaled matrix: Hs = Dk^-1 (V L V') Dk^-1 gives J* = L^1/2 V' Dk^-1 and
  // r0 = L^-1/2 V' Dk b*.
  const Eigen::VectorXd dk = jacobi(Hs);
  const Eigen::MatrixXd Hs_scaled = dk.asDiagonal() * (0.5 * (Hs + Hs.transpose())) * dk.asDiagonal();
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(Hs_scaled);
  const Eigen::VectorXd l = es.eigenvalues();
  const double lmax = std::max(l.maxCoeff(), 1e-300);
  std::vector<int> keep;
  for (int i = 0; i < nk; ++i)
    if (l[i] > eigen_threshold * lmax) keep.push_back(i);
  Eigen::MatrixXd Js(static_cast<int>(keep.size()), nk);
  Eigen::VectorXd r0(static_cast<int>(keep.size()));
  const Eigen::VectorXd dk_b = dk.cwiseProduct(bs);
  for (std::size_t q = 0; q < keep.size(); ++q) {
    const int i = keep[q];
    const double s = std::sqrt(l[i]);
    Js.row(static_cast<int>(q)) = s * es.eigenvectors().col(i).transpose() * dk.cwiseInverse().asDiagonal();
    r0[static_cast<int>(q)] = es.eigenvectors().col(i).dot(dk_b) / s;
  }
  // Kept variables the prior says nothing about (zero columns) are left out of it, so that it does
  // not tie, say, a landmark to the prior and keep it from being eliminated.
  std::vector<MarginalizationVariable> kept;
  std::vector<int> cols;
  if (kept_index) kept_index->clear();
  for (std::size_t i = 0; i < vars.size(); ++i) {
    if (vars[i].marginalize) continue;
    const int c = col[i] - nm, td = vars[i].tangent_dim();
    if (Js.middleCols(c, td).cwiseAbs().maxCoeff() == 0.0 && Hs.block(c, c, td, td).cwiseAbs().maxCoeff() == 0.0) continue;
    kept.push_back(vars[i]);
    for (int k = 0; k < td; ++k) cols.push_back(c + k);
    if (kept_index) kept_index->push_back(static_cast<int>(i));
  }
  if (kept.empty()) return nullptr;
  Eigen::MatrixXd Jk(Js.rows(), static_cast<int>(cols.size()));
  for (std::size_t k = 0; k < cols.size(); ++k) Jk.col(static_cast<int>(k)) = Js.col(cols[k]);
  Js = Jk;
  return std::make_shared<MarginalPrior>(std::move(kept), std::move(Js), std::move(r0));
}

}  // namespace sulvio
