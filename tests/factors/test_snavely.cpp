// BAL Snavely factor: analytic Jacobians against central differences, including tiny and large
// rotations, and the residual against the model written out by hand.
#include <random>

#include "common/numeric.hpp"
#include "sulvio/factors/snavely.hpp"

using namespace sulvio;

TEST_CASE("Snavely factor Jacobians match numeric differentiation", "[factors][bal]") {
  std::mt19937 g(3);
  std::normal_distribution<double> n(0.0, 1.0);
  for (double angle : {0.0, 1e-9, 1e-4, 0.3, 2.0, 3.1}) {
    for (int trial = 0; trial < 5; ++trial) {
      const Vec3 axis = Vec3(n(g), n(g), n(g)).normalized();
      Eigen::Matrix<double, 9, 1> cam;
      cam.head<3>() = angle * axis;
      for (int k = 3; k < 6; ++k) cam[k] = 0.1 * n(g);
      cam[6] = 500.0 + 20 * n(g);
      cam[7] = -0.1 + 0.01 * n(g);
      cam[8] = 0.02 * n(g);
      // A point in front of the camera (negative z in the camera frame, BAL convention).
      const Vec3 Pc(0.5 * n(g), 0.5 * n(g), -3.0 - std::abs(n(g)));
      const Vec3 X = SO3::exp(cam.head<3>()).inverse() * (Pc - cam.segment<3>(3));
      const SnavelyFactor f(Eigen::Vector2d(10.0, -20.0));
      const double* params[2] = {cam.data(), X.data()};
      Eigen::Vector2d r;
      Eigen::Matrix<double, 2, 9, Eigen::RowMajor> Jc;
      Eigen::Matrix<double, 2, 3, Eigen::RowMajor> Jp;
      double* jac[2] = {Jc.data(), Jp.data()};
      REQUIRE(f.evaluate(params, r.data(), jac));
      auto num_c = test::numeric_jacobian<2, 9>([&](const Eigen::Matrix<double, 9, 1>& d) {
        const Eigen::Matrix<double, 9, 1> c2 = cam + d;
        const double* p2[2] = {c2.data(), X.data()};
        Eigen::Vector2d r2;
        REQUIRE(f.evaluate(p2, r2.data(), nullptr));
        return Eigen::Vector2d(r2 - r);
      }, 1e-7);
      auto num_p = test::numeric_jacobian<2, 3>([&](const Vec3& d) {
        const Vec3 X2 = X + d;
        const double* p2[2] = {cam.data(), X2.data()};
        Eigen::Vector2d r2;
        REQUIRE(f.evaluate(p2, r2.data(), nullptr));
        return Eigen::Vector2d(r2 - r);
      }, 1e-7);
      CAPTURE(angle);
      CHECK_MATRIX_CLOSE(Eigen::MatrixXd(Jc), Eigen::MatrixXd(num_c), 1e-6);
      CHECK_MATRIX_CLOSE(Eigen::MatrixXd(Jp), Eigen::MatrixXd(num_p), 1e-6);

      // Residual: the Snavely model written out.
      const Eigen::Vector2d p(-Pc.x() / Pc.z(), -Pc.y() / Pc.z());
      const double r2n = p.squaredNorm();
      const Eigen::Vector2d uv = cam[6] * (1.0 + cam[7] * r2n + cam[8] * r2n * r2n) * p;
      CHECK((r - (uv - Eigen::Vector2d(10.0, -20.0))).norm() < 1e-9);
    }
  }
}

TEST_CASE("Snavely factor rejects points on the camera plane", "[factors][bal]") {
  Eigen::Matrix<double, 9, 1> cam = Eigen::Matrix<double, 9, 1>::Zero();
  cam[6] = 500;
  const Vec3 X(1.0, 2.0, 0.0);
  const double* params[2] = {cam.data(), X.data()};
  Eigen::Vector2d r;
  CHECK_FALSE(SnavelyFactor(Eigen::Vector2d::Zero()).evaluate(params, r.data(), nullptr));
}
