// A smooth continuous-time trajectory for simulation: a uniform cubic B-spline in position and a
// cumulative cubic B-spline on SO3 in rotation (Kim, Kim, Shin, "A general construction scheme for
// unit quaternion curves with simple high order derivatives", SIGGRAPH 1995; derivatives after Sommer,
// Usenko, Schubert, Demmel, Cremers, "Efficient Derivative Computation for Cumulative B-Splines on Lie
// Groups", CVPR 2020, here derived for the body-frame rate).
//
// Knots t_k = t0 + k dt; on [t_i, t_i+1) with u = (t - t_i)/dt the segment uses control points
// i-1 .. i+2 (so a spline with N control points covers [t0 + dt, t0 + (N-2) dt)):
//   p(t)   = sum_j B_j(u) p_(i-1+j)                          (uniform cubic B-spline basis B)
//   R(t)   = R_(i-1) Exp(b1 w1) Exp(b2 w2) Exp(b3 w3),  w_j = Log(R_(i-2+j)' R_(i-1+j)),
//            b_j(u) the cumulative basis,
//   omega_b = A3^T (A2^T (db1 w1) + db2 w2) + db3 w3,   A_j = Exp(b_j w_j), db_j = d b_j / dt,
// so that dR/dt = R hat(omega_b) (each A_j^T dA_j/dt = hat(db_j w_j) since w_j is fixed). The IMU of
// this motion is omega_b and f_b = R^T (p'' - g_w).
#pragma once

#include <vector>

#include "sulvio/core/sensors.hpp"

namespace sulvio {

class SplineTrajectory {
 public:
  /// Control points at t0_ns + k * dt_ns: positions and rotations (R_w_b). Needs >= 4 points.
  SplineTrajectory(int64_t t0_ns, int64_t dt_ns, std::vector<Vec3> positions, std::vector<SO3> rotations);

  /// Fit to a trajectory: position control points by linear least squares on all poses, rotation
  /// control points from the poses nearest each knot (approximating, not interpolating: the
  /// simulator writes the spline itself out as ground truth). dt_ns: knot spacing.
  static SplineTrajectory fit(const Trajectory& poses, int64_t dt_ns);

  int64_t start_ns() const { return t0_ + dt_; }
  int64_t knot0_ns() const { return t0_; }
  int64_t knot_spacing_ns() const { return dt_; }
  const std::vector<Vec3>& control_positions() const { return p_; }
  const std::vector<SO3>& control_rotations() const { return R_; }
  int64_t end_ns() const { return t0_ + static_cast<int64_t>(p_.size() - 2) * dt_ - 1; }

  struct State {
    SE3 T_w_b;
    Vec3 v_w = Vec3::Zero();      ///< m/s
    Vec3 a_w = Vec3::Zero();      ///< m/s^2, world acceleration
    Vec3 omega_b = Vec3::Zero();  ///< rad/s, body frame
  };
  /// Contract: start_ns() <= t_ns <= end_ns().
  State evaluate(int64_t t_ns) const;
  /// Ideal IMU sample (gyro = omega_b, accel = R'(a_w - g_w)) at t_ns.
  ImuSample imu(int64_t t_ns, const Vec3& gravity_w) const;

 private:
  int64_t t0_, dt_;
  std::vector<Vec3> p_;
  std::vector<SO3> R_;
  std::vector<Vec3> w_;  ///< w_k = Log(R_(k-1)' R_k), k >= 1
};

}  // namespace sulvio
