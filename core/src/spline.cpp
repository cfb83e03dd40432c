#include "sulvio/core/spline.hpp"

#include <Eigen/Cholesky>
#include <algorithm>

#include "sulvio/core/assert.hpp"

namespace sulvio {
namespace {

/// Uniform cubic B-spline basis and its first two derivatives (with respect to u) at u in [0, 1].
void basis(double u, double B[4], double dB[4], double ddB[4]) {
  const double u2 = u * u, u3 = u2 * u, m = 1.0 - u;
  B[0] = m * m * m / 6.0;
  B[1] = (3.0 * u3 - 6.0 * u2 + 4.0) / 6.0;
  B[2] = (-3.0 * u3 + 3.0 * u2 + 3.0 * u + 1.0) / 6.0;
  B[3] = u3 / 6.0;
  dB[0] = -m * m / 2.0;
  dB[1] = (3.0 * u2 - 4.0 * u) / 2.0;
  dB[2] = (-3.0 * u2 + 2.0 * u + 1.0) / 2.0;
  dB[3] = u2 / 2.0;
  ddB[0] = m;
  ddB[1] = 3.0 * u - 2.0;
  ddB[2] = -3.0 * u + 1.0;
  ddB[3] = u;
}

}  // namespace

SplineTrajectory::SplineTrajectory(int64_t t0_ns, int64_t dt_ns, std::vector<Vec3> positions, std::vector<SO3> rotations)
    : t0_(t0_ns), dt_(dt_ns), p_(std::move(positions)), R_(std::move(rotations)) {
  SULVIO_ASSERT(dt_ > 0, "knot spacing must be positive");
  SULVIO_ASSERT(p_.size() >= 4 && p_.size() == R_.size(), "a cubic spline needs >= 4 control points of each kind");
  w_.resize(R_.size(), Vec3::Zero());
  for (std::size_t k = 1; k < R_.size(); ++k) w_[k] = (R_[k - 1].inverse() * R_[k]).log();
}

SplineTrajectory SplineTrajectory::fit(const Trajectory& poses, int64_t dt_ns) {
  SULVIO_ASSERT(poses.size() >= 2 && dt_ns > 0, "fit needs poses and a positive knot spacing");
  const int64_t span = poses.back().t_ns - poses.front().t_ns;
  const int n = static_cast<int>(span / dt_ns) + 3;  // covers [t_first, t_last] with margins
  SULVIO_ASSERT(n >= 4, "trajectory shorter than one knot interval");
  const int64_t t0 = poses.front().t_ns - dt_ns;
  // Rotations: the pose nearest each knot.
  std::vector<SO3> R(static_cast<std::size_t>(n));
  std::size_t j = 0;
  for (int k = 0; k < n; ++k) {
    const int64_t t = t0 + static_cast<int64_t>(k) * dt_ns;
    while (j + 1 < poses.size() && std::llabs(poses[j + 1].t_ns - t) <= std::llabs(poses[j].t_ns - t)) ++j;
    R[static_cast<std::size_t>(k)] = poses[j].T_w_b.so3();
  }
  // Positions: least squares over all poses, with a tiny ridge so that knots without data stay put.
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(n, n);
  Eigen::MatrixXd b = Eigen::MatrixXd::Zero(n, 3);
  for (const auto& p : poses) {
    const double s = static_cast<double>(p.t_ns - t0) / static_cast<double>(dt_ns);
    const int i = std::clamp(static_cast<int>(std::floor(s)), 1, n - 3);
    double B[4], dB[4], ddB[4];
    basis(s - i, B, dB, ddB);
    for (int r = 0; r < 4; ++r) {
      for (int c = 0; c < 4; ++c) A(i - 1 + r, i - 1 + c) += B[r] * B[c];
      b.row(i - 1 + r) += B[r] * p.T_w_b.translation().transpose();
    }
  }
  const double ridge = 1e-9 * A.diagonal().maxCoeff();
  for (int k = 0; k < n; ++k) {
    A(k, k) += ridge;
    // Pull towards the nearest pose so that the ridge does not bias towards the origin.
    const int64_t t = t0 + static_cast<int64_t>(k) * dt_ns;
    const auto it = std::lower_bound(poses.begin(), poses.end(), t, [](const StampedPose& q, int64_t x) { return q.t_ns < x; });
    const StampedPose& q = it == poses.end() ? poses.back() : *it;
    b.row(k) += ridge * q.T_w_b.translation().transpose();
  }
  const Eigen::MatrixXd P = A.ldlt().solve(b);
  std::vector<Vec3> pos(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) pos[static_cast<std::size_t>(k)] = P.row(k).transpose();
  return SplineTrajectory(t0, dt_ns, std::move(pos), std::move(R));
}

SplineTrajectory::State SplineTrajectory::evaluate(int64_t t_ns) const {
  SULVIO_ASSERT(t_ns >= start_ns() && t_ns <= end_ns() + 1, "time outside the spline");
  const int64_t rel = t_ns - t0_;
  int i = static_cast<int>(rel / dt_);
  i = std::min(i, static_cast<int>(p_.size()) - 3);
  const double u = static_cast<double>(rel - static_cast<int64_t>(i) * dt_) / static_cast<double>(dt_);
  const double idt = 1e9 / static_cast<double>(dt_);
  double B[4], dB[4], ddB[4];
  basis(u, B, dB, ddB);
  State s;
  Vec3 p = Vec3::Zero();
  for (int j = 0; j < 4; ++j) {
    const Vec3& c = p_[static_cast<std::size_t>(i - 1 + j)];
    p += B[j] * c;
    s.v_w += dB[j] * idt * c;
    s.a_w += ddB[j] * idt * idt * c;
  }
  // Cumulative basis b_j = sum_{l >= j} B_l and its time derivative.
  SO3 R = R_[static_cast<std::size_t>(i - 1)];
  SO3 A[4];
  Vec3 d[4];
  for (int j = 1; j < 4; ++j) {
    double bj = 0.0, dbj = 0.0;
    for (int l = j; l < 4; ++l) bj += B[l], dbj += dB[l];
    const Vec3& w = w_[static_cast<std::size_t>(i - 1 + j)];
    A[j] = SO3::exp(bj * w);
    d[j] = dbj * idt * w;
    R = R * A[j];
  }
  s.omega_b = A[3].inverse() * (A[2].inverse() * d[1] + d[2]) + d[3];
  s.T_w_b = SE3(R, p);
  return s;
}

ImuSample SplineTrajectory::imu(int64_t t_ns, const Vec3& gravity_w) const {
  const State s = evaluate(t_ns);
  ImuSample m;
  m.t_ns = t_ns;
  m.gyro_rad_s = s.omega_b;
  m.accel_m_s2 = s.T_w_b.so3().inverse() * (s.a_w - gravity_w);
  return m;
}

}  // namespace sulvio
