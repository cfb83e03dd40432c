#include "sulvio/learning/pixel_covariance.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <vector>
#include <cmath>

namespace sulvio::learning {

bool point_jacobian(const CameraModel& camera, const SE3& T_w_c, const Vec3& p_w, Eigen::Matrix<double, 2, 3>* JR) {
  const SE3 T_c_w = T_w_c.inverse();
  const Vec3 p_c = T_c_w * p_w;
  Vec2 uv;
  Eigen::Matrix<double, 2, 3> J;
  if (!(p_c.z() > 0.0) || !camera.project(p_c, &uv, &J)) return false;
  *JR = J * T_c_w.rotation_matrix();
  return true;
}

bool pixel_covariance(const CameraModel& camera, const SE3& T_w_c, const Vec3& p_w, const Mat3& sigma_w, Mat2* C) {
  Eigen::Matrix<double, 2, 3> JR;
  if (!point_jacobian(camera, T_w_c, p_w, &JR)) return false;
  *C = JR * sigma_w * JR.transpose();
  return C->allFinite();
}

Mat2 information_from_covariance(const Mat2& C, const PixelMapping& m) {
  const double lo = m.min_sigma_px * m.min_sigma_px, hi = m.max_sigma_px * m.max_sigma_px;
  if (!C.allFinite()) return Mat2::Identity() * (1.0 / hi + m.lambda);
  // The eigen-decomposition of the symmetric 2x2 in closed form: it runs for every observation of
  // every window and tracked frame, and the iterative solver was a third of the learners' time.
  const double a = C(0, 0), d = C(1, 1), b = 0.5 * (C(0, 1) + C(1, 0));
  const double mean = 0.5 * (a + d), half = 0.5 * (a - d), r = std::hypot(half, b);
  const double e_small = mean - r, e_large = mean + r;
  Mat2 omega;
  if (e_small >= lo && e_large <= hi) {
    // No clipping: the plain inverse.
    const double det = a * d - b * b;
    omega << d / det, -b / det, -b / det, a / det;
  } else {
    // The unit eigenvector of the larger eigenvalue, from whichever row of (C - e_large I) is better
    // conditioned; a multiple of the identity (r = 0) has every direction as eigenvector.
    Vec2 v(1.0, 0.0);
    if (r > 0.0) {
      v = half >= 0.0 ? Vec2(half + r, b) : Vec2(b, r - half);
      v.normalize();
    }
    const double inv_small = 1.0 / std::clamp(e_small, lo, hi), inv_large = 1.0 / std::clamp(e_large, lo, hi);
    omega = inv_small * Mat2::Identity() + (inv_large - inv_small) * (v * v.transpose());
  }
  omega.diagonal().array() += m.lambda;
  return omega;
}

void view_jacobians(const Landmark& landmark, const Rig& rig, ViewJacobians* v) {
  const std::size_t n = landmark.observations.size();
  v->JR.resize(n);
  v->ok.assign(n, 0);
  v->usable = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const Observation& ob = landmark.observations[k];
    if (ob.camera < 0 || ob.camera > 1 || !rig.camera[ob.camera] || !point_jacobian(*rig.camera[ob.camera], ob.T_w_c, landmark.p_w, &v->JR[k])) continue;
    v->ok[k] = 1;
    ++v->usable;
  }
}

void map_views(const ViewJacobians& v, const Mat3& sigma_w, const PixelMapping& m, std::vector<Mat2>* out, std::vector<char>* mapped) {
  for (std::size_t k = 0; k < v.ok.size(); ++k) {
    if (!v.ok[k] || (*mapped)[k]) continue;
    const Mat2 C = v.JR[k] * sigma_w * v.JR[k].transpose();
    if (!C.allFinite()) continue;
    (*out)[k] = information_from_covariance(C, m);
    (*mapped)[k] = 1;
  }
}

bool triangulation_covariance(const Landmark& landmark, const Rig& rig, double sigma_px, Mat3* sigma_w) {
  ViewJacobians v;
  view_jacobians(landmark, rig, &v);
  return triangulation_covariance(v, sigma_px, sigma_w);
}

bool triangulation_covariance(const ViewJacobians& v, double sigma_px, Mat3* sigma_w) {
  Mat3 A = Mat3::Zero();
  for (std::size_t k = 0; k < v.ok.size(); ++k)
    if (v.ok[k]) A += v.JR[k].transpose() * v.JR[k];
  if (v.usable < 2 || !A.allFinite()) return false;
  const Eigen::SelfAdjointEigenSolver<Mat3> es(A);
  const Vec3 ev = es.eigenvalues();
  if (!(ev(0) > 0.0) || ev(2) / ev(0) > 1e12) return false;
  *sigma_w = es.eigenvectors() * ev.cwiseInverse().asDiagonal() * es.eigenvectors().transpose() * (sigma_px * sigma_px);
  return true;
}

bool triangulation_covariance_cached(const Landmark& lm, const Rig& rig, double sigma_px, Mat3* sigma_w) {
  struct Entry {
    bool valid = false, ok = false;
    std::uint64_t id = 0;
    std::size_t n = 0;
    const Rig* rig = nullptr;
    double sigma = 0.0;
    Vec3 p = Vec3::Zero(), front = Vec3::Zero(), back = Vec3::Zero();
    Mat3 cov = Mat3::Zero();
  };
  // Direct-mapped by id: tracking asks for the same snapshot landmarks frame after frame until the
  // next window, so a table (fixed size, no growth) keeps them where one entry kept only the last.
  constexpr std::size_t kEntries = 1024;
  thread_local std::vector<Entry> table(kEntries);
  Entry& e = table[static_cast<std::size_t>(lm.id) % kEntries];
  const std::size_t n = lm.observations.size();
  const Vec3 front = n ? lm.observations.front().T_w_c.translation() : Vec3::Zero();
  const Vec3 back = n ? lm.observations.back().T_w_c.translation() : Vec3::Zero();
  if (!(e.valid && e.id == lm.id && e.n == n && e.rig == &rig && e.sigma == sigma_px && e.p == lm.p_w && e.front == front && e.back == back)) {
    e.valid = true;
    e.id = lm.id;
    e.n = n;
    e.rig = &rig;
    e.sigma = sigma_px;
    e.p = lm.p_w;
    e.front = front;
    e.back = back;
    e.ok = triangulation_covariance(lm, rig, sigma_px, &e.cov);
  }
  if (e.ok) *sigma_w = e.cov;
  return e.ok;
}

bool multiview_covariance(const Landmark& landmark, int min_observations, bool diagonal, Mat3* sigma_w) {
  Mat3 S = Mat3::Zero();
  int n = 0;
  for (const Observation& ob : landmark.observations) {
    if (!ob.inlier || !(ob.bearing_c.z() > 0.0)) continue;
    const double d = (ob.T_w_c.inverse() * landmark.p_w).z();
    if (!(d > 0.0)) continue;
    const Vec3 x = ob.T_w_c * Vec3(d * ob.bearing_c.x() / ob.bearing_c.z(), d * ob.bearing_c.y() / ob.bearing_c.z(), d);
    const Vec3 e = x - landmark.p_w;
    S += e * e.transpose();
    ++n;
  }
  if (n < std::max(2, min_observations)) return false;
  S /= static_cast<double>(n - 1);
  if (diagonal) S = Mat3(S.diagonal().asDiagonal());
  if (!S.allFinite()) return false;
  *sigma_w = S;
  return true;
}

}  // namespace sulvio::learning
