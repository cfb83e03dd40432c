#include "sulvio/core/geometry.hpp"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <limits>

#include "sulvio/core/alignment.hpp"
#include "sulvio/core/assert.hpp"

namespace sulvio {
namespace {

using Mat32 = Eigen::Matrix<double, 3, 2>;

/// Tangent-plane error of a camera-frame point against a unit bearing, and optionally its Jacobian
/// with respect to the point (d r / d p_c = B' (I - u u') / |p_c|).
Vec2 bearing_error(const Vec3& p_c, const Mat32& B, Eigen::Matrix<double, 2, 3>* d_r_d_p = nullptr) {
  const double n = p_c.norm();
  const Vec3 u = p_c / n;
  if (d_r_d_p) *d_r_d_p = B.transpose() * (Mat3::Identity() - u * u.transpose()) / n;
  return B.transpose() * u;
}

// Polynomials in v, coefficients by ascending power.
template <std::size_t N, std::size_t M>
std::array<double, N + M - 1> poly_mul(const std::array<double, N>& a, const std::array<double, M>& b) {
  std::array<double, N + M - 1> c{};
  for (std::size_t i = 0; i < N; ++i)
    for (std::size_t j = 0; j < M; ++j) c[i + j] += a[i] * b[j];
  return c;
}
template <std::size_t N>
double poly_eval(const std::array<double, N>& a, double x) {
  double y = 0.0;
  for (std::size_t i = N; i-- > 0;) y = y * x + a[i];
  return y;
}

/// Real roots of a quartic c0 + c1 x + ... + c4 x^4 (c4 != 0): eigenvalues of the companion matrix,
/// polished by Newton's method on the polynomial.
std::vector<double> quartic_real_roots(const std::array<double, 5>& c) {
  std::vector<double> roots;
  if (!(std::abs(c[4]) > 0.0)) return roots;
  Eigen::Matrix4d C = Eigen::Matrix4d::Zero();
  for (int i = 0; i < 3; ++i) C(i + 1, i) = 1.0;
  for (int i = 0; i < 4; ++i) C(i, 3) = -c[static_cast<std::size_t>(i)] / c[4];
  const Eigen::EigenSolver<Eigen::Matrix4d> es(C, /*computeEigenvectors=*/false);
  if (es.info() != Eigen::Success) return roots;
  const std::array<double, 4> d = {c[1], 2.0 * c[2], 3.0 * c[3], 4.0 * c[4]};
  for (int i = 0; i < 4; ++i) {
    const std::complex<double> z = es.eigenvalues()[i];
    if (std::abs(z.imag()) > 1e-6 * std::max(1.0, std::abs(z.real()))) continue;
    double x = z.real();
    for (int it = 0; it < 5; ++it) {
      const double dp = poly_eval(d, x);
      if (dp == 0.0) break;
      x -= poly_eval(c, x) / dp;
    }
    roots.push_back(x);
  }
  return roots;
}

/// splitmix64: a small, seedable generator whose sequence does not depend on the standard library.
struct SplitMix {
  std::uint64_t s;
  std::uint64_t next() {
    std::uint64_t z = (s += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
  }
  std::size_t below(std::size_t n) { return static_cast<std::size_t>(next() % n); }
};

}  // namespace

Eigen::Matrix<double, 3, 2> tangent_basis(const Vec3& b) {
  // Any vector not parallel to b, orthogonalized.
  const Vec3 a = std::abs(b.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY();
  const Vec3 e1 = (a - a.dot(b) * b).normalized();
  Mat32 B;
  B.col(0) = e1;
  B.col(1) = b.cross(e1);
  return B;
}

bool triangulate(const std::vector<SE3>& T_w_c, const std::vector<Vec3>& bearing_c, Vec3* p_w, TriangulationInfo* info) {
  SULVIO_ASSERT(T_w_c.size() == bearing_c.size() && T_w_c.size() >= 2, "triangulation needs two or more views");
  const std::size_t n = T_w_c.size();
  // Linear: b_i x (R_c_w p + t_c_w) = 0, two independent rows per view (the tangent basis).
  Eigen::MatrixXd A(2 * n, 4);
  std::vector<SE3> T_c_w(n);
  std::vector<Mat32> B(n);
  for (std::size_t i = 0; i < n; ++i) {
    T_c_w[i] = T_w_c[i].inverse();
    B[i] = tangent_basis(bearing_c[i].normalized());
    const Mat3 R = T_c_w[i].rotation_matrix();
    const Vec3 t = T_c_w[i].translation();
    const Eigen::Matrix<double, 2, 3> BR = B[i].transpose() * R;
    A.block<2, 3>(2 * static_cast<Eigen::Index>(i), 0) = BR;
    A.block<2, 1>(2 * static_cast<Eigen::Index>(i), 3) = B[i].transpose() * t;
  }
  const Eigen::JacobiSVD<Eigen::MatrixXd> svd(A, Eigen::ComputeFullV);
  const Eigen::Vector4d h = svd.matrixV().col(3);
  if (!(std::abs(h[3]) > 1e-12 * h.head<3>().norm())) return false;  // at infinity
  Vec3 p = h.head<3>() / h[3];
  // Gauss-Newton on the tangent-plane errors.
  int it = 0;
  for (; it < 10; ++it) {
    Mat3 H = Mat3::Zero();
    Vec3 g = Vec3::Zero();
    for (std::size_t i = 0; i < n; ++i) {
      const Vec3 pc = T_c_w[i] * p;
      Eigen::Matrix<double, 2, 3> J;
      const Vec2 r = bearing_error(pc, B[i], &J);
      const Eigen::Matrix<double, 2, 3> Jw = J * T_c_w[i].rotation_matrix();
      H += Jw.transpose() * Jw;
      g += Jw.transpose() * r;
    }
    const Eigen::LDLT<Mat3> ldlt(H);
    if (ldlt.info() != Eigen::Success) break;
    const Vec3 dp = -ldlt.solve(g);
    if (!dp.allFinite()) break;
    p += dp;
    if (dp.norm() < 1e-10 * std::max(1.0, p.norm())) {
      ++it;
      break;
    }
  }
  if (!p.allFinite()) return false;
  TriangulationInfo tri;
  tri.iterations = it;
  tri.min_depth = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < n; ++i) {
    const Vec3 pc = T_c_w[i] * p;
    tri.min_depth = std::min(tri.min_depth, pc.dot(bearing_c[i].normalized()));
    tri.max_error = std::max(tri.max_error, bearing_error(pc, B[i]).norm());
    for (std::size_t k = 0; k < i; ++k) {
      const Vec3 a = (T_w_c[i].translation() - p).normalized(), b = (T_w_c[k].translation() - p).normalized();
      tri.parallax_rad = std::max(tri.parallax_rad, std::atan2(a.cross(b).norm(), a.dot(b)));
    }
  }
  *p_w = p;
  if (info) *info = tri;
  return tri.min_depth > 0.0;
}

std::vector<SE3> solve_p3p(const std::array<Vec3, 3>& p_w, const std::array<Vec3, 3>& bearing_c) {
  std::vector<SE3> out;
  const Vec3 f1 = bearing_c[0].normalized(), f2 = bearing_c[1].normalized(), f3 = bearing_c[2].normalized();
  const double a2 = (p_w[1] - p_w[2]).squaredNorm(), b2 = (p_w[0] - p_w[2]).squaredNorm(), c2 = (p_w[0] - p_w[1]).squaredNorm();
  if (!(a2 > 0.0 && b2 > 0.0 && c2 > 0.0)) return out;
  const double ca = f2.dot(f3), cb = f1.dot(f3), cg = f1.dot(f2);
  const double K1 = (a2 - c2) / b2, K2 = c2 / b2;
  // Q(v) = 1 + v^2 - 2 v cos b;  u = N(v) / D(v) with N = K1 Q - v^2 + 1, D = 2 (cos g - v cos a);
  // then 1 + u^2 - 2 u cos g - K2 Q = 0 times D^2 is the quartic.
  const std::array<double, 3> Q = {1.0, -2.0 * cb, 1.0};
  const std::array<double, 3> N = {K1 + 1.0, -2.0 * K1 * cb, K1 - 1.0};
  const std::array<double, 2> D = {2.0 * cg, -2.0 * ca};
  const auto DD = poly_mul(D, D);
  const auto NN = poly_mul(N, N);
  const auto ND = poly_mul(N, D);
  const auto QDD = poly_mul(Q, DD);
  std::array<double, 5> P{};
  for (std::size_t i = 0; i < 3; ++i) P[i] += DD[i];
  for (std::size_t i = 0; i < 5; ++i) P[i] += NN[i] - K2 * QDD[i];
  for (std::size_t i = 0; i < 4; ++i) P[i] -= 2.0 * cg * ND[i];
  for (double v : quartic_real_roots(P)) {
    if (!(v > 0.0)) continue;
    const double Dv = poly_eval(D, v);
    if (std::abs(Dv) < 1e-12) continue;
    const double u = poly_eval(N, v) / Dv;
    const double Qv = poly_eval(Q, v);
    if (!(u > 0.0) || !(Qv > 0.0)) continue;
    const double s1 = std::sqrt(b2 / Qv);
    const std::vector<Vec3> pc = {s1 * f1, u * s1 * f2, v * s1 * f3};
    const std::vector<Vec3> pw = {p_w[0], p_w[1], p_w[2]};
    const Alignment al = align_trajectories(AlignmentMode::kSE3, pw, pc);  // p_c = R p_w + t
    const SE3 T(al.R, al.t);
    // The three points must be reproduced (a spurious root of the multiplied-out quartic is not).
    double err = 0.0;
    for (std::size_t k = 0; k < 3; ++k) err = std::max(err, (T * p_w[k] - pc[k]).norm());
    if (err > 1e-6 * std::sqrt(std::max({a2, b2, c2}))) continue;
    out.push_back(T);
  }
  return out;
}

bool refine_pose(const std::vector<Vec3>& p_w, const std::vector<Vec3>& bearing_c, SE3* T_c_w, int iterations) {
  SULVIO_ASSERT(p_w.size() == bearing_c.size(), "one bearing per point");
  if (p_w.size() < 3) return false;
  std::vector<Mat32> B(p_w.size());
  for (std::size_t i = 0; i < p_w.size(); ++i) B[i] = tangent_basis(bearing_c[i].normalized());
  SE3 T = *T_c_w;
  for (int it = 0; it < iterations; ++it) {
    Mat6 H = Mat6::Zero();
    Vec6 g = Vec6::Zero();
    for (std::size_t i = 0; i < p_w.size(); ++i) {
      Eigen::Matrix<double, 3, 6> d_pc_d_T;
      const Vec3 pc = T.act(p_w[i], &d_pc_d_T);
      Eigen::Matrix<double, 2, 3> J;
      const Vec2 r = bearing_error(pc, B[i], &J);
      const Eigen::Matrix<double, 2, 6> Jt = J * d_pc_d_T;
      H += Jt.transpose() * Jt;
      g += Jt.transpose() * r;
    }
    const Eigen::LDLT<Mat6> ldlt(H);
    if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().minCoeff() > 1e-12 * ldlt.vectorD().maxCoeff())) return false;
    const Vec6 d = -ldlt.solve(g);
    if (!d.allFinite()) return false;
    T = T.plus(d);
    if (d.norm() < 1e-12) break;
  }
  *T_c_w = T;
  return true;
}

bool pnp_ransac(const std::vector<Vec3>& p_w, const std::vector<Vec3>& bearing_c, const PnpOptions& o, PnpResult* result) {
  SULVIO_ASSERT(p_w.size() == bearing_c.size(), "one bearing per point");
  const std::size_t n = p_w.size();
  if (n < 4 || static_cast<int>(n) < o.min_inliers) return false;
  std::vector<Vec3> b(n);
  for (std::size_t i = 0; i < n; ++i) b[i] = bearing_c[i].normalized();
  const double cos_thr = std::cos(o.threshold_rad);
  auto classify = [&](const SE3& T, std::vector<char>* in) {
    int count = 0;
    in->assign(n, 0);
    for (std::size_t i = 0; i < n; ++i) {
      const Vec3 pc = T * p_w[i];
      const double d = pc.norm();
      if (d > 0.0 && pc.dot(b[i]) >= cos_thr * d) (*in)[i] = 1, ++count;
    }
    return count;
  };
  SplitMix rng{o.seed};
  int best = -1;
  SE3 best_T;
  std::vector<char> in, best_in;
  int needed = o.max_iterations, it = 0;
  for (; it < needed && it < o.max_iterations; ++it) {
    std::size_t k[3];
    k[0] = rng.below(n);
    do k[1] = rng.below(n); while (k[1] == k[0]);
    do k[2] = rng.below(n); while (k[2] == k[0] || k[2] == k[1]);
    const std::array<Vec3, 3> pw = {p_w[k[0]], p_w[k[1]], p_w[k[2]]};
    const std::array<Vec3, 3> bc = {b[k[0]], b[k[1]], b[k[2]]};
    for (const SE3& T : solve_p3p(pw, bc)) {
      if (o.rotation_prior && (o.rotation_prior->inverse() * T.so3()).log().norm() > o.prior_max_angle_rad) continue;
      const int c = classify(T, &in);
      if (c > best) {
        best = c, best_T = T, best_in = in;
        // Iterations for the confidence at this inlier ratio: log(1 - p) / log(1 - w^3).
        const double w = static_cast<double>(c) / static_cast<double>(n);
        const double denom = std::log(std::max(1e-12, 1.0 - w * w * w));
        // In double first: the quotient can exceed INT_MAX for a weak best hypothesis.
        needed = denom < 0.0 ? static_cast<int>(std::min<double>(o.max_iterations, std::ceil(std::log(1.0 - o.confidence) / denom)))
                             : o.max_iterations;
      }
    }
  }
  if (best < std::max(4, o.min_inliers)) return false;
  if (o.refine) {
    for (int round = 0; round < 2; ++round) {
      std::vector<Vec3> ip, ib;
      for (std::size_t i = 0; i < n; ++i)
        if (best_in[i]) ip.push_back(p_w[i]), ib.push_back(b[i]);
      SE3 T = best_T;
      if (!refine_pose(ip, ib, &T)) break;
      const int c = classify(T, &in);
      if (c < best) break;
      best = c, best_T = T, best_in = in;
    }
  }
  if (best < o.min_inliers) return false;
  result->T_c_w = best_T;
  result->inliers = best_in;
  result->num_inliers = best;
  result->iterations = it;
  return true;
}

}  // namespace sulvio
