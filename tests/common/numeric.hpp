// Test helpers: central-difference Jacobians through a retraction, and a matrix comparison that
// prints both matrices when it fails (style guide, tests 1).
#pragma once

#include <Eigen/Core>
#include <catch2/catch.hpp>
#include <cmath>
#include <random>
#include <sstream>
#include <utility>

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

/// Eigenvalues (smaller, larger) of the structure tensor of central differences over the pixels
/// [x0, x1] x [y0, y1] of an image read through at(x, y); summed, or with mean the mean per pixel.
/// A corner measure computed apart from the frontend's (tests of the detector and the textures).
template <typename At>
std::pair<double, double> structure_eigenvalues(const At& at, int x0, int x1, int y0, int y1, bool mean) {
  double a = 0, b = 0, c = 0;
  int n = 0;
  for (int v = y0; v <= y1; ++v)
    for (int u = x0; u <= x1; ++u) {
      const double gx = 0.5 * (at(u + 1, v) - at(u - 1, v)), gy = 0.5 * (at(u, v + 1) - at(u, v - 1));
      a += gx * gx, b += gx * gy, c += gy * gy, ++n;
    }
  if (mean && n > 0) a /= n, b /= n, c /= n;
  const double m = 0.5 * (a + c), h = std::sqrt(0.25 * (a - c) * (a - c) + b * b);
  return {m - h, m + h};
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
