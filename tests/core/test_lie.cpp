// SO3 / SE3: the shared manifold invariant suite, and every analytic Jacobian against central
// differences at random points, near theta = 0 and near theta = pi.
#include <random>

#include "common/numeric.hpp"
#include "sulvio/core/se3.hpp"

using namespace sulvio;
using sulvio::test::numeric_jacobian;

namespace {

std::mt19937& rng() {
  static std::mt19937 g(12345);
  return g;
}

Vec3 random_axis() {
  std::normal_distribution<double> n(0.0, 1.0);
  Vec3 a(n(rng()), n(rng()), n(rng()));
  return a.normalized();
}

/// Rotation vectors covering the regimes: generic, tiny, zero, close to pi, exactly pi.
std::vector<Vec3> rotation_samples() {
  std::uniform_real_distribution<double> u(0.1, 3.0);
  std::vector<Vec3> s;
  for (int i = 0; i < 10; ++i) s.push_back(u(rng()) * random_axis());
  for (double t : {0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.049, 0.051}) s.push_back(t * random_axis());
  for (double e : {1e-3, 1e-5}) s.push_back((M_PI - e) * random_axis());
  return s;
}

template <typename G>
typename G::Tangent make_tangent(const Vec3& theta);
template <>
Vec3 make_tangent<SO3>(const Vec3& theta) {
  return theta;
}
template <>
Vec6 make_tangent<SE3>(const Vec3& theta) {
  std::normal_distribution<double> n(0.0, 1.0);
  Vec6 xi;
  xi << n(rng()), n(rng()), n(rng()), theta;
  return xi;
}

template <typename G>
bool group_close(const G& a, const G& b, double tol) {
  return (b.inverse() * a).log().norm() < tol;
}

/// The invariant suite shared by every state type (style guide, tests 2).
template <typename G>
void manifold_invariants() {
  using T = typename G::Tangent;
  constexpr int N = G::kDof;
  const T zero = T::Zero();
  std::normal_distribution<double> n(0.0, 0.3);
  for (const Vec3& th : rotation_samples()) {
    CAPTURE(th.transpose(), th.norm());
    const T xi = make_tangent<G>(th);
    const G X = G::exp(xi);
    const G Y = G::exp(make_tangent<G>(rotation_samples()[0]));
    T d;
    for (int i = 0; i < N; ++i) d[i] = n(rng());

    // Plus(x, 0) = x, Minus(x, x) = 0, Minus(Plus(x, d), x) = d, Plus(y, Minus(x, y)) = x.
    CHECK(group_close(X.plus(zero), X, 1e-12));
    CHECK(X.minus(X).norm() < 1e-12);
    CHECK((X.plus(d).minus(X) - d).norm() < 1e-9);
    CHECK(group_close(Y.plus(X.minus(Y)), X, 1e-9));
    // Log(Exp(xi)) = xi for angles below pi; Exp(Log(X)) = X always.
    if (th.norm() < M_PI - 1e-4) {
      CHECK((X.log() - xi).norm() < 1e-9 * std::max(1.0, xi.norm()));
    }
    CHECK(group_close(G::exp(X.log()), X, 1e-12));
    // Inverse and identity.
    CHECK(group_close(X * X.inverse(), G::identity(), 1e-12));
    // Adjoint: X Exp(d) = Exp(Adj d) X.
    CHECK(group_close(X * G::exp(d), G::exp(X.adjoint() * d) * X, 1e-9));

    // Jacobians against numeric differentiation through the right retraction.
    using J = Eigen::Matrix<double, N, N>;
    J A, B;
    G::exp(xi, &A);
    auto num_exp = numeric_jacobian<N, N>([&](const T& e) { return T(G::exp(xi + e).minus(X)); });
    CHECK_MATRIX_CLOSE(A, num_exp, 1e-6);

    // Jacobian of log, away from the branch cut at pi where Log jumps.
    if (th.norm() < M_PI - 1e-4) {
      X.log(&A);
      auto num_log = numeric_jacobian<N, N>([&](const T& e) { return T(X.plus(e).log() - X.log()); });
      CHECK_MATRIX_CLOSE(A, num_log, 1e-6);
    }

    X.inverse(&A);
    auto num_inv = numeric_jacobian<N, N>([&](const T& e) { return T(X.plus(e).inverse().minus(X.inverse())); });
    CHECK_MATRIX_CLOSE(A, num_inv, 1e-6);

    X.compose(Y, &A, &B);
    const G Z = X * Y;
    auto num_c1 = numeric_jacobian<N, N>([&](const T& e) { return T((X.plus(e) * Y).minus(Z)); });
    auto num_c2 = numeric_jacobian<N, N>([&](const T& e) { return T((X * Y.plus(e)).minus(Z)); });
    CHECK_MATRIX_CLOSE(A, num_c1, 1e-6);
    CHECK_MATRIX_CLOSE(B, num_c2, 1e-6);

    const T m = X.minus(Y, &A, &B);
    if (m.template tail<3>().norm() < M_PI - 1e-4) {
      auto num_m1 = numeric_jacobian<N, N>([&](const T& e) { return T(X.plus(e).minus(Y) - m); });
      auto num_m2 = numeric_jacobian<N, N>([&](const T& e) { return T(X.minus(Y.plus(e)) - m); });
      CHECK_MATRIX_CLOSE(A, num_m1, 1e-6);
      CHECK_MATRIX_CLOSE(B, num_m2, 1e-6);
    }

    // Group action on a point.
    const Vec3 p(0.3, -1.2, 2.5);
    Eigen::Matrix<double, 3, N> Jx;
    Mat3 Jp;
    const Vec3 y = X.act(p, &Jx, &Jp);
    auto num_a1 = numeric_jacobian<3, N>([&](const T& e) { return Vec3(X.plus(e) * p - y); });
    auto num_a2 = numeric_jacobian<3, 3>([&](const Vec3& e) { return Vec3(X * (p + e) - y); });
    CHECK_MATRIX_CLOSE(Jx, num_a1, 1e-6);
    CHECK_MATRIX_CLOSE(Jp, num_a2, 1e-6);
  }
}

}  // namespace

TEST_CASE("SO3 manifold invariants and Jacobians", "[core][lie]") { manifold_invariants<SO3>(); }
TEST_CASE("SE3 manifold invariants and Jacobians", "[core][lie]") { manifold_invariants<SE3>(); }

TEST_CASE("SO3 left/right Jacobians and their inverses", "[core][lie]") {
  for (const Vec3& w : rotation_samples()) {
    CAPTURE(w.norm());
    // Jl(w) = Jr(-w), Jr(w) = R(w)^T Jl(w), and the inverses are inverses.
    CHECK_MATRIX_CLOSE(so3_left_jacobian(w), so3_right_jacobian(-w), 1e-14);
    CHECK_MATRIX_CLOSE(so3_right_jacobian(w), SO3::exp(w).matrix().transpose() * so3_left_jacobian(w), 1e-12);
    CHECK_MATRIX_CLOSE(Mat3(so3_right_jacobian_inv(w) * so3_right_jacobian(w)), Mat3::Identity(), 1e-12);
    CHECK_MATRIX_CLOSE(Mat3(so3_left_jacobian_inv(w) * so3_left_jacobian(w)), Mat3::Identity(), 1e-12);
    // The left Jacobian as a derivative: Exp(w + d) = Exp(Jl d) Exp(w).
    const SO3 R = SO3::exp(w);
    auto num_l = numeric_jacobian<3, 3>([&](const Vec3& d) { return Vec3((SO3::exp(w + d) * R.inverse()).log()); });
    CHECK_MATRIX_CLOSE(so3_left_jacobian(w), num_l, 1e-6);
  }
}

TEST_CASE("SE3 left/right Jacobians and their inverses", "[core][lie]") {
  for (const Vec3& th : rotation_samples()) {
    CAPTURE(th.norm());
    const Vec6 xi = make_tangent<SE3>(th);
    CHECK_MATRIX_CLOSE(Mat6(se3_left_jacobian_inv(xi) * se3_left_jacobian(xi)), Mat6::Identity(), 1e-10);
    CHECK_MATRIX_CLOSE(Mat6(se3_right_jacobian_inv(xi) * se3_right_jacobian(xi)), Mat6::Identity(), 1e-10);
    const SE3 T = SE3::exp(xi);
    auto num_l = numeric_jacobian<6, 6>([&](const Vec6& d) { return Vec6((SE3::exp(xi + d) * T.inverse()).log()); });
    CHECK_MATRIX_CLOSE(se3_left_jacobian(xi), num_l, 1e-6);
    // Jr(xi) = Adj(Exp(xi))^-1 Jl(xi).
    CHECK_MATRIX_CLOSE(se3_right_jacobian(xi), Mat6(T.inverse().adjoint() * se3_left_jacobian(xi)), 1e-10);
  }
}

TEST_CASE("SO3 log is exact at and near pi", "[core][lie]") {
  for (int i = 0; i < 20; ++i) {
    const Vec3 axis = random_axis();
    for (double e : {0.0, 1e-14, 1e-10, 1e-7}) {
      const Vec3 w = (M_PI - e) * axis;
      // Build the rotation from a matrix, as a user would, to exercise the matrix path.
      const Mat3 R = Eigen::AngleAxisd(M_PI - e, axis).toRotationMatrix();
      const Vec3 l = SO3::from_matrix(R).log();
      CHECK(std::abs(l.norm() - (M_PI - e)) < 1e-12);
      // At pi the axis sign is arbitrary; the rotation it gives is not.
      CHECK((SO3::exp(l).matrix() - R).norm() < 1e-12);
      if (e > 0.0) CHECK((l - w).norm() < 1e-9);
    }
  }
}

TEST_CASE("SO3 exp/log keep full precision near zero", "[core][lie]") {
  for (double t : {1e-300, 1e-20, 1e-12, 1e-8, 1e-5}) {
    const Vec3 w = t * Vec3(0.6, -0.8, 0.0);
    const Vec3 l = SO3::exp(w).log();
    CHECK((l - w).norm() <= 1e-14 * t + 1e-300);
  }
}

TEST_CASE("SE3 acts as a rigid transform", "[core][lie]") {
  const SE3 T_a_b(SO3::exp(Vec3(0.1, -0.2, 0.3)), Vec3(1, 2, 3));
  const SE3 T_b_c(SO3::exp(Vec3(-0.4, 0.0, 0.2)), Vec3(-1, 0.5, 0));
  const Vec3 p_c(0.5, 0.25, -2);
  // Inner indices cancel: T_a_c = T_a_b * T_b_c.
  CHECK(((T_a_b * T_b_c) * p_c - T_a_b * (T_b_c * p_c)).norm() < 1e-14);
  const Mat4 M = T_a_b.matrix() * T_b_c.matrix();
  CHECK(((T_a_b * T_b_c).matrix() - M).norm() < 1e-14);
  CHECK((SE3::from_matrix(M).matrix() - M).norm() < 1e-14);
}
