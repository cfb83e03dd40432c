// Test helpers: central-difference Jacobians through a retraction, and a matrix comparison that
// prints both matrices when it fails (style guide, tests 1).
#pragma once

#include <Eigen/Core>
#include <catch2/catch.hpp>
#include <random>
#include <sstream>

namespace sulvio::test {

/// d f(x (+) d) / d d at d = 0 by central differences; f takes the perturbation vector directly, so
/// the caller chooses the retraction on the input and the local difference on the output.
template <int M, int N, typename F>
Eigen::Matrix<double, M, N> numeric_jacobian(F&& f, double h = 1e-6) {
  Eigen::Matrix<double, M, N> J;
  for (int i = 0; i < N; ++i) {
    Eigen::Matrix<double, N, 1> d = Eigen::Matrix<double, N, 1>::Zero();
    d[i] = h;
    const Eigen::Matrix<double, M, 1> fp = f(d);
    d[i] = -h;
    const Eigen::Matrix<double, M, 1> fm = f(d);
    J.col(i) = (fp - fm) / (2.0 * h);
  }
  return J;
}

/// Max absolute entry difference, scaled by max(1, |B|_max).
template <typename A, typename B>
bool matrices_close(const Eigen::MatrixBase<A>& a, const Eigen::MatrixBase<B>& b, double tol, std::string* msg) {
  const double scale = std::max(1.0, b.cwiseAbs().maxCoeff());
  const double err = (a - b).cwiseAbs().maxCoeff() / scale;
  if (err <= tol && std::isfinite(err)) return true;
  std::ostringstream os;
  os.precision(12);
  os << "max scaled difference " << err << " > " << tol << "\nanalytic:\n" << a << "\nreference:\n" << b << "\n";
  *msg = os.str();
  return false;
}

}  // namespace sulvio::test

/// Compare two matrices; on failure print both.
#define CHECK_MATRIX_CLOSE(a, b, tol)                                  \
  do {                                                                 \
    std::string sulvio_msg_;                                           \
    const bool sulvio_ok_ = ::sulvio::test::matrices_close((a), (b), (tol), &sulvio_msg_); \
    INFO(sulvio_msg_);                                                 \
    CHECK(sulvio_ok_);                                                 \
  } while (0)
