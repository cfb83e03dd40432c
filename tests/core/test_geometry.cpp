// Geometry: triangulation, P3P and RANSAC PnP against configurations with known truth.
#include <catch2/catch.hpp>
#include <random>

#include "sulvio/core/camera.hpp"
#include "sulvio/core/geometry.hpp"

using namespace sulvio;

namespace {

struct Rng {
  std::mt19937 g;
  std::normal_distribution<double> n{0.0, 1.0};
  explicit Rng(unsigned s) : g(s) {}
  double operator()() { return n(g); }
  Vec3 v3() { return Vec3(n(g), n(g), n(g)); }
  SE3 pose(double trans = 1.0, double rot = 0.5) {
    Vec6 xi;
    for (int i = 0; i < 6; ++i) xi[i] = (i < 3 ? trans : rot) * n(g);
    return SE3::exp(xi);
  }
};

/// A camera pose T_w_c looking at the world point `target` from `centre`.
SE3 look_at(const Vec3& centre, const Vec3& target) {
  const Vec3 z = (target - centre).normalized();
  const Vec3 x = Vec3(0, 0, 1).cross(z).normalized();
  Mat3 R;
  R << x, z.cross(x), z;
  return SE3(SO3::from_matrix(R), centre);
}

/// Unit bearing of p_w seen from T_w_c, with angular noise of sigma_rad on the tangent plane.
Vec3 bearing(const SE3& T_w_c, const Vec3& p_w, Rng& rng, double sigma_rad = 0.0) {
  const Vec3 b = (T_w_c.inverse() * p_w).normalized();
  const Eigen::Matrix<double, 3, 2> B = tangent_basis(b);
  return (b + B * Vec2(sigma_rad * rng(), sigma_rad * rng())).normalized();
}

}  // namespace

TEST_CASE("Tangent basis is orthonormal and perpendicular to the bearing", "[core][geometry]") {
  Rng rng(1);
  for (int i = 0; i < 100; ++i) {
    const Vec3 b = i == 0 ? Vec3::UnitX() : rng.v3().normalized();
    const Eigen::Matrix<double, 3, 2> B = tangent_basis(b);
    CHECK((B.transpose() * B - Eigen::Matrix2d::Identity()).norm() < 1e-12);
    CHECK((B.transpose() * b).norm() < 1e-12);
  }
}

TEST_CASE("Triangulation is exact without noise and reports parallax and depth", "[core][geometry]") {
  Rng rng(2);
  for (int trial = 0; trial < 200; ++trial) {
    const Vec3 X = Vec3(0.0, 0.0, 0.0) + 2.0 * rng.v3();
    const int views = 2 + trial % 4;
    std::vector<SE3> T;
    std::vector<Vec3> b;
    for (int k = 0; k < views; ++k) {
      T.push_back(look_at(X + Vec3(3.0, 0.0, 0.0) + 0.5 * rng.v3(), X + 0.3 * rng.v3()));
      b.push_back(bearing(T.back(), X, rng));
    }
    Vec3 p;
    TriangulationInfo info;
    REQUIRE(triangulate(T, b, &p, &info));
    CHECK((p - X).norm() < 1e-8);
    CHECK(info.max_error < 1e-10);
    CHECK(info.min_depth > 1.0);
  }
  // Stereo pair 0.11 m apart, point 4 m ahead: parallax 2 atan(0.055 / 4).
  const SE3 c0 = look_at(Vec3(0, 0, 0), Vec3(10, 0, 0));
  const SE3 c1 = c0 * SE3(SO3(), Vec3(0.11, 0, 0));
  const Vec3 X = c0 * Vec3(0.055, 0.0, 4.0);
  Vec3 p;
  TriangulationInfo info;
  REQUIRE(triangulate({c0, c1}, {bearing(c0, X, rng), bearing(c1, X, rng)}, &p, &info));
  CHECK(info.parallax_rad == Approx(2.0 * std::atan(0.055 / 4.0)).epsilon(1e-9));
  CHECK(info.min_depth == Approx(std::hypot(0.055, 4.0)).epsilon(1e-9));
  // Rays that meet behind both cameras (bearings pointing away from the point) are refused.
  CHECK_FALSE(triangulate({c0, c1}, {-(c0.inverse() * X).normalized(), -(c1.inverse() * X).normalized()}, &p, &info));
  CHECK(info.min_depth < 0.0);
}

TEST_CASE("Triangulation with noise: errors match first-order propagation (Monte-Carlo)", "[core][geometry]") {
  // Two views 0.5 m apart, a point 4 m away, 1 mrad noise. First-order covariance from the stacked
  // tangent-plane Jacobians: Sigma = sigma^2 (J'J)^-1; the sample's mean NEES must be near 3.
  Rng rng(3);
  const Vec3 X(4.0, 0.2, -0.1);
  const std::vector<SE3> T = {look_at(Vec3(0, -0.25, 0), X), look_at(Vec3(0, 0.25, 0), X), look_at(Vec3(0.3, 0, 0.3), X)};
  const double sigma = 1e-3;
  Mat3 H = Mat3::Zero();
  for (const SE3& Twc : T) {
    const SE3 Tcw = Twc.inverse();
    const Vec3 pc = Tcw * X;
    const Eigen::Matrix<double, 3, 2> B = tangent_basis(pc.normalized());
    const Eigen::Matrix<double, 2, 3> J = B.transpose() * (Mat3::Identity() - pc.normalized() * pc.normalized().transpose()) / pc.norm() *
                                          Tcw.rotation_matrix();
    H += J.transpose() * J / (sigma * sigma);
  }
  const Mat3 info = H;
  double nees = 0.0;
  const int trials = 2000;
  for (int t = 0; t < trials; ++t) {
    std::vector<Vec3> b;
    for (const SE3& Twc : T) b.push_back(bearing(Twc, X, rng, sigma));
    Vec3 p;
    REQUIRE(triangulate(T, b, &p));
    nees += (p - X).dot(info * (p - X));
  }
  nees /= trials;
  CHECK(nees == Approx(3.0).margin(0.25));  // standard error of the mean: sqrt(6 / 2000) = 0.055
}

TEST_CASE("P3P returns the true pose among at most four solutions", "[core][geometry]") {
  Rng rng(4);
  int found = 0;
  const int trials = 500;
  for (int t = 0; t < trials; ++t) {
    const SE3 T_c_w = rng.pose(2.0, 1.0);
    std::array<Vec3, 3> pw, bc;
    for (std::size_t k = 0; k < 3; ++k) {
      const Vec3 pc = Vec3(rng(), rng(), 0.0) + Vec3(0, 0, 3.0 + std::abs(2.0 * rng()));
      pw[k] = T_c_w.inverse() * pc;
      bc[k] = pc.normalized();
    }
    const std::vector<SE3> sols = solve_p3p(pw, bc);
    CHECK(sols.size() <= 4);
    double best = 1e9;
    for (const SE3& S : sols) best = std::min(best, (S.inverse() * T_c_w).log().norm());
    found += best < 1e-6;
  }
  // The quartic can lose a root only in near-degenerate draws (two points almost on one ray).
  CHECK(found >= trials - 2);
}

TEST_CASE("RANSAC PnP finds the pose and rejects the outliers", "[core][geometry]") {
  Rng rng(5);
  for (int trial = 0; trial < 20; ++trial) {
    const SE3 T_w_c = look_at(Vec3(0, 0, 0) + 0.5 * rng.v3(), Vec3(5, 0, 0) + rng.v3());
    std::vector<Vec3> pw, bc;
    std::vector<char> outlier;
    for (int i = 0; i < 120; ++i) {
      const Vec3 pc(1.5 * rng(), 1.0 * rng(), 2.0 + 4.0 * std::abs(rng()));
      pw.push_back(T_w_c * pc);
      const bool out = i % 3 == 0;  // a third are wrong matches
      outlier.push_back(out);
      bc.push_back(out ? (pc + Vec3(0.5 + std::abs(rng()), rng(), 0.0)).normalized() : bearing(T_w_c, pw.back(), rng, 5e-4));
    }
    PnpOptions o;
    o.threshold_rad = 3e-3;
    o.seed = 11 + static_cast<std::uint64_t>(trial);
    PnpResult res;
    REQUIRE(pnp_ransac(pw, bc, o, &res));
    const SE3 err = res.T_c_w * T_w_c;
    CHECK(err.translation().norm() < 0.02);
    CHECK(err.so3().log().norm() < 2e-3);
    int wrong = 0;
    for (std::size_t i = 0; i < pw.size(); ++i) wrong += res.inliers[i] == outlier[i];
    CHECK(wrong <= 2);
    // A rotation prior 90 degrees off admits no hypothesis.
    o.rotation_prior = SO3::exp(Vec3(0, 0, M_PI / 2)) * T_w_c.so3().inverse();
    CHECK_FALSE(pnp_ransac(pw, bc, o, &res));
  }
}

TEST_CASE("Pixels per radian near the axis: the focal length of a pinhole camera", "[core][geometry]") {
  const PinholeCamera plain(752, 480, Vec4(458.654, 457.296, 367.215, 248.375), DistortionModel::kNone, Vec4::Zero());
  CHECK(pixels_per_radian(plain) == Approx(458.654).epsilon(1e-6));
  // EuRoC's radtan distortion barely changes it at the centre.
  const PinholeCamera euroc(752, 480, Vec4(458.654, 457.296, 367.215, 248.375), DistortionModel::kRadTan,
                            Vec4(-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05));
  CHECK(pixels_per_radian(euroc) == Approx(458.654).epsilon(1e-3));
}
