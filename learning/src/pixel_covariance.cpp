#include "sulvio/learning/pixel_covariance.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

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
    const double inv_small = 1.0 / std::min(std::max(e_small, lo), hi), inv_large = 1.0 / std::min(std::max(e_large, lo), hi);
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
  // The key, of fixed size so that a lookup costs the same for every track length: sigma_px, the
  // landmark's position, its observation count, the first and last views' camera and pose, and the
  // rig's camera models. A window's BA moves every variable, so a landmark whose position is
  // bit-identical has views that are too.
  constexpr std::size_t kKey = 1 + 3 + 1 + 2 * 8 + 2;
  using Key = std::array<double, kKey>;
  struct Entry {
    bool valid = false, ok = false;
    std::uint64_t id = 0;
    Key key{};
    Mat3 cov = Mat3::Zero();
  };
  Key key{};
  std::size_t k = 0;
  key[k++] = sigma_px;
  for (int i = 0; i < 3; ++i) key[k++] = lm.p_w[i];
  key[k++] = static_cast<double>(lm.observations.size());
  for (const Observation* ob : {lm.observations.empty() ? nullptr : &lm.observations.front(), lm.observations.empty() ? nullptr : &lm.observations.back()}) {
    key[k++] = ob ? static_cast<double>(ob->camera) : -1.0;
    for (int i = 0; i < 4; ++i) key[k++] = ob ? ob->T_w_c.quaternion().coeffs()[i] : 0.0;
    for (int i = 0; i < 3; ++i) key[k++] = ob ? ob->T_w_c.translation()[i] : 0.0;
  }
  for (int c = 0; c < 2; ++c) key[k++] = static_cast<double>(reinterpret_cast<std::uintptr_t>(rig.camera[c].get()));
  // Direct-mapped by id: tracking asks for the same snapshot landmarks frame after frame until the
  // next window, so a table (fixed size, no growth) keeps them where one entry kept only the last.
  constexpr std::size_t kEntries = 1024;
  thread_local std::vector<Entry> table(kEntries);
  Entry& e = table[static_cast<std::size_t>(lm.id) % kEntries];
  if (!(e.valid && e.id == lm.id && e.key == key)) {
    e.valid = true;
    e.id = lm.id;
    e.key = key;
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
