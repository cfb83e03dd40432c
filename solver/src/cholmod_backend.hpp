// Internal: CHOLMOD supernodal Cholesky of a symmetric matrix given as the upper triangle in CSC with
// a fixed pattern. The symbolic analysis (fill-reducing ordering, supernodes) is done once per
// pattern; each factorize() reuses it.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

namespace sulvio::solver {

class CholmodBackend {
 public:
  /// colptr (n+1) and rowind describe the upper triangle (full diagonal blocks allowed: entries below
  /// the diagonal are ignored by CHOLMOD for stype = 1).
  CholmodBackend(int n, const std::vector<int>& colptr, const std::vector<int>& rowind);
  ~CholmodBackend();
  CholmodBackend(const CholmodBackend&) = delete;
  CholmodBackend& operator=(const CholmodBackend&) = delete;

  /// Numeric factorization of the matrix with these values (same order as rowind). False if the
  /// matrix is not positive definite.
  bool factorize(const double* values);
  /// Floating-point operations of one numeric factorization, from the symbolic analysis.
  double flops() const;
  /// Reciprocal condition estimate of the last factorization (cheap: from the diagonal of L).
  double rcond() const;
  /// Solve A X = B in place (B is n x k, column-major).
  bool solve(Eigen::MatrixXd* B);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace sulvio::solver
