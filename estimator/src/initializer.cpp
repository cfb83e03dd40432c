#include "sulvio/estimator/initializer.hpp"

#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "sulvio/core/assert.hpp"
#include "sulvio/core/geometry.hpp"
#include "sulvio/core/time.hpp"

namespace sulvio::estimator {
namespace {

Vec3 bearing_of(const Vec2& xy) { return Vec3(xy.x(), xy.y(), 1.0).normalized(); }

std::string format(const char* fmt, double a = 0, double b = 0, double c = 0, double d = 0, double e = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, fmt, a, b, c, d, e);
  return buf;
}

/// Median pixel motion of the features seen in both frames (cam0); infinity with fewer than 10.
double median_motion_px(const std::vector<FeatureObservation>& a, const std::vector<FeatureObservation>& b) {
  std::unordered_map<std::uint64_t, Vec2> at;
  for (const auto& f : a) at.emplace(f.id, f.px0);
  std::vector<double> d;
  for (const auto& f : b) {
    const auto it = at.find(f.id);
    if (it != at.end()) d.push_back((f.px0 - it->second).norm());
  }
  if (d.size() < 10) return std::numeric_limits<double>::infinity();
  const auto mid = d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2);
  std::nth_element(d.begin(), mid, d.end());
  return *mid;
}

}  // namespace

SO3 gravity_aligned_rotation(const Vec3& accel_mean_b) {
  return SO3(Eigen::Quaterniond::FromTwoVectors(accel_mean_b.normalized(), Vec3::UnitZ()));
}

AlignmentResult align_visual_inertial(const std::vector<int64_t>& t_ns, const std::vector<SE3>& T_vo_b, const ImuBuffer& imu,
                                      const ImuNoise& noise, const InitOptions& o, double gravity_m_s2) {
  SULVIO_ASSERT(t_ns.size() == T_vo_b.size(), "one pose per stamp");
  AlignmentResult res;
  const std::size_t n = t_ns.size();
  if (n < 3) {
    res.why = "fewer than 3 keyframes";
    return res;
  }
  if (!imu.covers(t_ns.front(), t_ns.back())) {
    res.why = "the IMU does not cover the keyframes";
    return res;
  }
  // Gyro bias: two Gauss-Newton steps, re-integrating at the new bias.
  Vec3 bg = Vec3::Zero();
  std::vector<ImuPreintegration> pre;
  for (int it = 0; it < 3; ++it) {
    pre.clear();
    for (std::size_t i = 0; i + 1 < n; ++i) {
      ImuPreintegration p(bg, Vec3::Zero(), noise);
      imu.integrate(t_ns[i], t_ns[i + 1], &p);
      pre.push_back(std::move(p));
    }
    if (it == 2) break;
    Mat3 H = Mat3::Zero();
    Vec3 g = Vec3::Zero();
    for (std::size_t i = 0; i + 1 < n; ++i) {
      const SO3 R_ij = T_vo_b[i].so3().inverse() * T_vo_b[i + 1].so3();
      const Vec3 e = (pre[i].delta_R().inverse() * R_ij).log();
      const Mat3& J = pre[i].d_R_d_bg();
      H += J.transpose() * J;
      g += J.transpose() * e;
    }
    bg += H.ldlt().solve(g);
  }
  res.b_g = bg;
  // Velocities and gravity: x = [v_0 .. v_{n-1}, g] (3n + 3); two blocks of rows per pair.
  const int nv = static_cast<int>(3 * n);
  auto solve = [&](bool gravity_free, const Vec3& g_dir, Eigen::VectorXd* x, double* residual) {
    const int nx = nv + (gravity_free ? 3 : 2);
    const Eigen::Matrix<double, 3, 2> B = tangent_basis(g_dir);
    Eigen::MatrixXd A = Eigen::MatrixXd::Zero(static_cast<int>(6 * (n - 1)), nx);
    Eigen::VectorXd y = Eigen::VectorXd::Zero(static_cast<int>(6 * (n - 1)));
    for (std::size_t i = 0; i + 1 < n; ++i) {
      const double dt = pre[i].dt_s();
      const int r = static_cast<int>(6 * i), ci = static_cast<int>(3 * i), cj = static_cast<int>(3 * (i + 1));
      const Mat3 Ri = T_vo_b[i].rotation_matrix();
      Vec3 yp = T_vo_b[i + 1].translation() - T_vo_b[i].translation() - Ri * pre[i].delta_p();
      Vec3 yv = Ri * pre[i].delta_v();
      A.block<3, 3>(r, ci) = Mat3::Identity() * dt;
      A.block<3, 3>(r + 3, ci) = -Mat3::Identity();
      A.block<3, 3>(r + 3, cj) = Mat3::Identity();
      if (gravity_free) {
        A.block<3, 3>(r, nv) = 0.5 * dt * dt * Mat3::Identity();
        A.block<3, 3>(r + 3, nv) = -dt * Mat3::Identity();
      } else {
        // g = G (g_dir + B d): the fixed part moves to the right-hand side.
        const Vec3 g0 = gravity_m_s2 * g_dir;
        yp -= 0.5 * dt * dt * g0;
        yv += dt * g0;
        A.block<3, 2>(r, nv) = 0.5 * dt * dt * gravity_m_s2 * B;
        A.block<3, 2>(r + 3, nv) = -dt * gravity_m_s2 * B;
      }
      y.segment<3>(r) = yp;
      y.segment<3>(r + 3) = yv;
    }
    *x = A.colPivHouseholderQr().solve(y);
    const Eigen::VectorXd e = A * *x - y;
    double sq = 0.0;
    for (std::size_t i = 0; i + 1 < n; ++i) sq += e.segment<3>(static_cast<int>(6 * i)).squaredNorm();
    *residual = std::sqrt(sq / static_cast<double>(n - 1));
  };
  Eigen::VectorXd x;
  double residual = 0.0;
  solve(true, Vec3::UnitZ(), &x, &residual);
  Vec3 g = x.segment<3>(nv);
  res.gravity_norm = g.norm();
  if (!x.allFinite() || !(std::abs(res.gravity_norm - gravity_m_s2) <= o.align_gravity_tolerance * gravity_m_s2)) {
    res.why = format("|g| = %.3f m/s^2 is not within %.0f%% of %.3f", res.gravity_norm, 100.0 * o.align_gravity_tolerance, gravity_m_s2);
    return res;
  }
  Vec3 dir = g.normalized();
  for (int it = 0; it < 4; ++it) {
    solve(false, dir, &x, &residual);
    const Eigen::Matrix<double, 3, 2> B = tangent_basis(dir);
    dir = (dir + B * x.segment<2>(nv)).normalized();
  }
  res.g_vo = gravity_m_s2 * dir;
  res.residual_m = residual;
  for (std::size_t i = 0; i < n; ++i) res.v_vo.push_back(x.segment<3>(static_cast<int>(3 * i)));
  if (!(residual <= o.align_max_residual_m)) {
    res.why = format("position residual %.4f m above %.4f m", residual, o.align_max_residual_m);
    return res;
  }
  res.ok = true;
  return res;
}

Initializer::Initializer(const EstimatorOptions& options, std::shared_ptr<const learning::Rig> rig, const ImuNoise& noise)
    : o_(options), rig_(std::move(rig)), noise_(noise) {}

void Initializer::reset() {
  frames_.clear();
  vo_.clear();
  vo_points_.clear();
}

bool Initializer::try_static(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu, Result* r) {
  const InitOptions& io = o_.init;
  const int64_t t0 = t_ns - s_to_ns(io.window_s);
  if (frames_.empty() || frames_.front().t_ns > t0 || !imu.covers(t0, t_ns)) return false;
  // The frame closest to the window's start.
  const Frame* start = &frames_.front();
  for (const Frame& f : frames_)
    if (f.t_ns <= t0) start = &f;
  Vec3 gm, am;
  double gs, as;
  imu.statistics(t0, t_ns, &gm, &am, &gs, &as);
  const double motion = median_motion_px(start->features, features);
  if (!(as <= io.static_max_accel_std_m_s2 && gs <= io.static_max_gyro_std_rad_s && motion <= io.static_max_motion_px)) return false;
  int stereo = 0;
  for (const auto& f : features) stereo += f.stereo;
  if (stereo < io.min_stereo_landmarks) return false;
  gyro_bias_ = gm;
  Keyframe k;
  k.state.t_ns = t_ns;
  k.state.T_w_b = SE3(gravity_aligned_rotation(am), Vec3::Zero());
  k.state.b_g = gm;
  k.state.b_a = (am.norm() - o_.imu.gravity_m_s2) * am.normalized();
  k.features = features;
  r->ready = true;
  r->at_rest = true;
  r->keyframes = {k};
  // Up (the specific force at rest) in the body frame; the tilt is the rotation that takes it to +z.
  const Vec3 up = am.normalized();
  const double tilt = std::acos(std::clamp(up.z(), -1.0, 1.0));
  r->message = format("static start over %.2f s (accel std %.3f m/s^2, gyro std %.4f rad/s, median image motion %.2f px)", io.window_s, as, gs,
                      motion) +
               format(": up in the body frame (%.4f, %.4f, %.4f), tilt %.2f deg", up.x(), up.y(), up.z(), tilt * 180 / M_PI) +
               format(", gyro bias |b_g| %.4f rad/s, accel bias along gravity %.3f m/s^2", gm.norm(), am.norm() - o_.imu.gravity_m_s2);
  return true;
}

void Initializer::add_vo_points(const VoKeyframe& k) {
  const SE3 T0 = k.T_vo_b * rig_->T_b_c[0], T1 = k.T_vo_b * rig_->T_b_c[1];
  for (const auto& f : k.features) {
    if (!f.stereo || vo_points_.count(f.id)) continue;
    Vec3 p;
    TriangulationInfo info;
    if (!triangulate({T0, T1}, {bearing_of(f.xy0), bearing_of(f.xy1)}, &p, &info)) continue;
    if (info.min_depth < o_.mapping.min_depth_m || info.min_depth > 20.0) continue;
    vo_points_[f.id] = p;
  }
}

bool Initializer::try_moving(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu, Result* r) {
  const InitOptions& io = o_.init;
  if (vo_.empty()) {
    int stereo = 0;
    for (const auto& f : features) stereo += f.stereo;
    if (stereo < io.min_stereo_landmarks) return false;
    vo_.push_back({t_ns, SE3(), features});
    add_vo_points(vo_.back());
    return false;
  }
  if (t_ns - vo_.back().t_ns < s_to_ns(io.align_keyframe_dt_s)) return false;
  // Pose by P3P RANSAC against the VO points (cam0), then the body pose.
  std::vector<Vec3> pw, bc;
  for (const auto& f : features) {
    const auto it = vo_points_.find(f.id);
    if (it == vo_points_.end()) continue;
    pw.push_back(it->second);
    bc.push_back(bearing_of(f.xy0));
  }
  PnpOptions po;
  po.threshold_rad = o_.tracking.ransac_threshold_px / pixels_per_radian(*rig_->camera[0]);
  po.min_inliers = std::max(10, o_.tracking.min_inliers);
  PnpResult pr;
  if (pw.size() < 10 || !pnp_ransac(pw, bc, po, &pr)) {
    // Lost: start the visual odometry again from this frame.
    r->message = "initialization: visual odometry lost its points, restarting it";
    vo_.clear();
    vo_points_.clear();
    return false;
  }
  vo_.push_back({t_ns, pr.T_c_w.inverse() * rig_->T_b_c[0].inverse(), features});
  add_vo_points(vo_.back());
  if (vo_.size() < 3 || dt_s(vo_.front().t_ns, vo_.back().t_ns) < io.window_s) return false;
  std::vector<int64_t> ts;
  std::vector<SE3> poses;
  for (const auto& k : vo_) ts.push_back(k.t_ns), poses.push_back(k.T_vo_b);
  const AlignmentResult al = align_visual_inertial(ts, poses, imu, noise_, io, o_.imu.gravity_m_s2);
  if (!al.ok) {
    r->message = "visual-inertial alignment refused (" + al.why + "); retrying without the oldest keyframe";
    vo_.erase(vo_.begin());
    return false;
  }
  // World = VO rotated so that gravity is -z.
  const SO3 R_w_vo(Eigen::Quaterniond::FromTwoVectors(al.g_vo.normalized(), -Vec3::UnitZ()));
  const SE3 T_w_vo(R_w_vo, Vec3::Zero());
  gyro_bias_ = al.b_g;
  r->keyframes.clear();
  double vmax = 0.0;
  for (std::size_t i = 0; i < vo_.size(); ++i) {
    Keyframe k;
    k.state.t_ns = vo_[i].t_ns;
    k.state.T_w_b = T_w_vo * vo_[i].T_vo_b;
    k.state.v_w = R_w_vo * al.v_vo[i];
    k.state.b_g = al.b_g;
    k.features = vo_[i].features;
    vmax = std::max(vmax, k.state.v_w.norm());
    r->keyframes.push_back(std::move(k));
  }
  r->ready = true;
  r->message = format("moving start: visual-inertial alignment of %.0f keyframes over %.2f s: |g| %.3f m/s^2 before fixing, residual %.4f m",
                      static_cast<double>(vo_.size()), dt_s(vo_.front().t_ns, vo_.back().t_ns), al.gravity_norm, al.residual_m) +
               format(", gyro bias |b_g| %.4f rad/s, speed up to %.2f m/s", al.b_g.norm(), vmax);
  return true;
}

Initializer::Result Initializer::add_frame(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu) {
  Result r;
  frames_.push_back({t_ns, features});
  while (frames_.size() > 2 && dt_s(frames_[1].t_ns, t_ns) >= o_.init.window_s) frames_.pop_front();
  if (try_static(t_ns, features, imu, &r)) return r;
  try_moving(t_ns, features, imu, &r);
  return r;
}

}  // namespace sulvio::estimator
