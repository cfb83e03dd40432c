#include "cholmod_backend.hpp"

#include <cholmod.h>

#include <cstring>

#include "sulvio/core/assert.hpp"

namespace sulvio::solver {

struct CholmodBackend::Impl {
  cholmod_common common;
  cholmod_sparse* A = nullptr;
  cholmod_factor* L = nullptr;
  int n = 0;
  bool factorized = false;
};

CholmodBackend::CholmodBackend(int n, const std::vector<int>& colptr, const std::vector<int>& rowind)
    : impl_(std::make_unique<Impl>()) {
  Impl& m = *impl_;
  m.n = n;
  cholmod_start(&m.common);
  m.common.supernodal = CHOLMOD_SUPERNODAL;
  m.common.print = 0;
  // AMD only: METIS' nested dissection costs more to analyse than it saves on these small systems.
  m.common.nmethods = 1;
  m.common.method[0].ordering = CHOLMOD_AMD;
  m.common.postorder = 1;
  m.common.quick_return_if_not_posdef = 1;
  const std::size_t nnz = rowind.size();
  m.A = cholmod_allocate_sparse(static_cast<size_t>(n), static_cast<size_t>(n), nnz, /*sorted=*/1, /*packed=*/1,
                                /*stype=*/1, CHOLMOD_REAL, &m.common);
  SULVIO_ASSERT(m.A != nullptr, "cholmod_allocate_sparse failed");
  std::memcpy(m.A->p, colptr.data(), sizeof(int) * colptr.size());
  std::memcpy(m.A->i, rowind.data(), sizeof(int) * nnz);
  std::memset(m.A->x, 0, sizeof(double) * nnz);
  m.L = cholmod_analyze(m.A, &m.common);
  SULVIO_ASSERT(m.L != nullptr, "cholmod_analyze failed");
}

CholmodBackend::~CholmodBackend() {
  Impl& m = *impl_;
  if (m.L) cholmod_free_factor(&m.L, &m.common);
  if (m.A) cholmod_free_sparse(&m.A, &m.common);
  cholmod_finish(&m.common);
}

bool CholmodBackend::factorize(const double* values) {
  Impl& m = *impl_;
  std::memcpy(m.A->x, values, sizeof(double) * m.A->nzmax);
  const int ok = cholmod_factorize(m.A, m.L, &m.common);
  m.factorized = ok && m.common.status == CHOLMOD_OK && m.L->minor == m.L->n;
  return m.factorized;
}

double CholmodBackend::flops() const { return impl_->common.fl; }

double CholmodBackend::rcond() const { return impl_->factorized ? cholmod_rcond(impl_->L, &impl_->common) : 0.0; }

bool CholmodBackend::solve(Eigen::MatrixXd* B) {
  Impl& m = *impl_;
  if (!m.factorized) return false;
  cholmod_dense b;
  b.nrow = static_cast<size_t>(B->rows());
  b.ncol = static_cast<size_t>(B->cols());
  b.nzmax = b.nrow * b.ncol;
  b.d = b.nrow;
  b.x = B->data();
  b.z = nullptr;
  b.xtype = CHOLMOD_REAL;
  b.dtype = CHOLMOD_DOUBLE;
  cholmod_dense* x = cholmod_solve(CHOLMOD_A, m.L, &b, &m.common);
  if (!x) return false;
  std::memcpy(B->data(), x->x, sizeof(double) * b.nzmax);
  cholmod_free_dense(&x, &m.common);
  return true;
}

}  // namespace sulvio::solver
