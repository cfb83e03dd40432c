// Test helpers: synthetic bundle-adjustment problems with known truth.
#pragma once

#include <memory>
#include <random>
#include <vector>

#include "sulvio/core/factor.hpp"
#include "sulvio/solver/problem.hpp"
#include "sulvio/solver/values.hpp"

namespace sulvio::test {

/// Pinhole reprojection of a world point X by a camera pose T_w_c (SE3), no distortion:
/// r = f * [x/z, y/z] + c - uv with p_c = T_w_c^-1 X. Jacobians w.r.t. the right tangent of T_w_c:
/// T Exp(d) gives p_c' = Exp(-d) p_c = p_c - rho + hat(p_c) theta.
class PinholeSe3Factor final : public SizedFactor<2, 6, 3> {
 public:
  PinholeSe3Factor(const Vec2& uv, double f, const Vec2& c) : uv_(uv), f_(f), c_(c) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override {
    const SE3 T = load_se3(params[0]);
    const Vec3 X(params[1][0], params[1][1], params[1][2]);
    const Mat3 Rt = T.rotation_matrix().transpose();
    const Vec3 p = Rt * (X - T.translation());
    if (p.z() < 1e-6) return false;
    const double iz = 1.0 / p.z();
    Residual r(residual);
    r = f_ * Vec2(p.x() * iz, p.y() * iz) + c_ - uv_;
    if (jacobians) {
      Eigen::Matrix<double, 2, 3> d_r_d_p;
      d_r_d_p << f_ * iz, 0.0, -f_ * p.x() * iz * iz, 0.0, f_ * iz, -f_ * p.y() * iz * iz;
      if (jacobians[0]) {
        Jacobian<0> J(jacobians[0]);
        J.leftCols<3>() = -d_r_d_p;
        J.rightCols<3>() = d_r_d_p * hat(p);
      }
      if (jacobians[1]) {
        Jacobian<1> J(jacobians[1]);
        J = d_r_d_p * Rt;
      }
    }
    return true;
  }

 private:
  Vec2 uv_;
  double f_;
  Vec2 c_;
};

/// Prior on a point: r = X - X0 (3-vector residual, exercises the generic landmark kernel).
class PointPriorFactor final : public SizedFactor<3, 3> {
 public:
  explicit PointPriorFactor(const Vec3& X0) : X0_(X0) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override {
    Residual r(residual);
    r = Eigen::Map<const Vec3>(params[0]) - X0_;
    if (jacobians && jacobians[0]) Jacobian<0>(jacobians[0]).setIdentity();
    return true;
  }

 private:
  Vec3 X0_;
};

/// Prior on a pose: r = Log(T0^-1 T) (plain factor, no landmark). d r / d T = Jr^-1(r).
class PosePriorFactor final : public SizedFactor<6, 6> {
 public:
  explicit PosePriorFactor(const SE3& T0) : T0_(T0) {}
  bool evaluate(const double* const* params, double* residual, double* const* jacobians) const override {
    Mat6 J;
    Residual r(residual);
    r = load_se3(params[0]).minus(T0_, &J);
    if (jacobians && jacobians[0]) {
      Jacobian<0> Jm(jacobians[0]);
      Jm = J;
    }
    return true;
  }

 private:
  SE3 T0_;
};

struct SyntheticBa {
  solver::Values values;
  solver::Problem problem;
  std::vector<solver::VarId> poses, points;
  std::vector<SE3> true_poses;
  std::vector<Vec3> true_points;
};

/// Cameras on an arc looking at a cloud of points; noise-free observations; the start is perturbed.
inline SyntheticBa make_synthetic_ba(int num_poses, int num_points, double pose_noise, double point_noise, unsigned seed = 1) {
  std::mt19937 g(seed);
  std::normal_distribution<double> n(0.0, 1.0);
  SyntheticBa ba;
  const double f = 400.0;
  const Vec2 c(320, 240);
  for (int i = 0; i < num_poses; ++i) {
    const double a = -0.6 + 1.2 * i / std::max(1, num_poses - 1);
    const Vec3 center(4.0 * std::sin(a), 0.3 * std::cos(3 * a), -4.0 * std::cos(a));
    // Look at the origin: z axis towards -center.
    const Vec3 z = (-center).normalized();
    const Vec3 x = Vec3(0, 1, 0).cross(z).normalized();
    const Vec3 y = z.cross(x);
    Mat3 R;
    R << x, y, z;
    ba.true_poses.emplace_back(SO3::from_matrix(R), center);
  }
  for (int j = 0; j < num_points; ++j) ba.true_points.emplace_back(1.5 * n(g), 1.5 * n(g), 1.5 * n(g));
  for (int i = 0; i < num_poses; ++i) {
    Vec6 d;
    for (int k = 0; k < 6; ++k) d[k] = pose_noise * n(g);
    ba.poses.push_back(ba.values.add_se3(ba.true_poses[static_cast<std::size_t>(i)].plus(d)));
  }
  for (int j = 0; j < num_points; ++j) {
    const Vec3 X = ba.true_points[static_cast<std::size_t>(j)] + point_noise * Vec3(n(g), n(g), n(g));
    ba.points.push_back(ba.values.add_vector(X));
    ba.problem.set_eliminate(ba.points.back());
  }
  for (int i = 0; i < num_poses; ++i) {
    for (int j = 0; j < num_points; ++j) {
      const Vec3 p = ba.true_poses[static_cast<std::size_t>(i)].inverse() * ba.true_points[static_cast<std::size_t>(j)];
      if (p.z() < 0.5) continue;
      const Vec2 uv = f * Vec2(p.x() / p.z(), p.y() / p.z()) + c;
      ba.problem.add_factor(std::make_shared<PinholeSe3Factor>(uv, f, c),
                            {ba.poses[static_cast<std::size_t>(i)], ba.points[static_cast<std::size_t>(j)]});
    }
  }
  return ba;
}

}  // namespace sulvio::test
