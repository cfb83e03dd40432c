#include "sulvio/estimator/window.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <mutex>
#include <set>

#include "sulvio/core/assert.hpp"
#include "weights.hpp"
#include "sulvio/core/geometry.hpp"
#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/factors/marginalization.hpp"
#include "sulvio/factors/priors.hpp"
#include "sulvio/factors/reprojection.hpp"

namespace sulvio::estimator {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }


Vec3 bearing_of(const Vec2& xy) { return Vec3(xy.x(), xy.y(), 1.0).normalized(); }

/// Whitened squared residual of a problem entry at the values, and the unwhitened residual.
bool entry_chi2(const solver::FactorEntry& e, const solver::Values& values, double* chi2, Vec2* raw) {
  const double* params[2] = {values.data(e.vars[0]), values.data(e.vars[1])};
  Vec2 r;
  if (!e.factor->evaluate(params, r.data(), nullptr) || !r.allFinite()) return false;
  if (raw) *raw = r;
  const Vec2 w = e.sqrt_info.size() ? Eigen::Matrix2d(e.sqrt_info) * r : r;
  *chi2 = w.squaredNorm();
  return true;
}

}  // namespace

SlidingWindow::SlidingWindow(const EstimatorOptions& options, std::shared_ptr<const learning::Rig> rig, const ImuNoise& noise,
                             learning::UncertaintyLearner* learner, std::shared_mutex* learner_mutex)
    : o_(options),
      rig_(std::move(rig)),
      noise_(noise),
      gravity_(0.0, 0.0, -options.imu.gravity_m_s2),
      learner_(learner),
      learner_mutex_(learner_mutex),
      huber_(std::make_shared<solver::HuberLoss>(options.mapping.huber_px)) {
  solver::SolverOptions so;
  so.num_threads = o_.mapping.solver_threads;
  so.max_iterations = o_.mapping.max_iterations;
  so.function_tolerance = o_.mapping.function_tolerance;
  solver_ = std::make_unique<solver::Solver>(problem_, values_, so);
}

SlidingWindow::~SlidingWindow() = default;

NavState SlidingWindow::state_of(const Kf& k) const {
  NavState s;
  s.t_ns = k.t_ns;
  s.T_w_b = values_.se3(k.pose);
  s.v_w = values_.vector(k.vel);
  s.b_g = values_.vector(k.bias).head<3>();
  s.b_a = values_.vector(k.bias).tail<3>();
  return s;
}

const SlidingWindow::Kf* SlidingWindow::keyframe(std::uint64_t seq) const {
  for (const Kf& k : kfs_)
    if (k.seq == seq) return &k;
  return nullptr;
}

SE3 SlidingWindow::T_w_c(const Kf& k, int cam) const { return values_.se3(k.pose) * rig_->T_b_c[cam]; }

void SlidingWindow::add_imu_factors(Kf& k, const Kf& prev, const std::vector<ImuSample>& imu) {
  const Vec6 b = values_.vector(prev.bias);
  k.pre = std::make_shared<ImuPreintegration>(
      ImuPreintegration::integrate_window(imu, prev.t_ns, k.t_ns, b.head<3>(), b.tail<3>(), noise_));
  k.imu = problem_.add_factor(std::make_shared<ImuFactor>(k.pre, gravity_), {prev.pose, prev.vel, prev.bias, k.pose, k.vel},
                              sqrt_information(k.pre->covariance()));
  k.walk = problem_.add_factor(std::make_shared<BiasRandomWalkFactor>(), {prev.bias, k.bias},
                               sqrt_information(BiasRandomWalkFactor::covariance(noise_, k.pre->dt_s())));
}

void SlidingWindow::reintegrate_if_needed() {
  for (std::size_t i = 1; i < kfs_.size(); ++i) {
    Kf& k = kfs_[i];
    if (!k.pre || k.imu < 0) continue;
    const Vec6 b = values_.vector(kfs_[i - 1].bias);
    if (!k.pre->needs_reintegration(b.head<3>(), b.tail<3>())) continue;
    auto pre = std::make_shared<ImuPreintegration>(*k.pre);
    pre->reintegrate(b.head<3>(), b.tail<3>());
    k.pre = pre;
    problem_.remove_factor(k.imu);
    k.imu = problem_.add_factor(std::make_shared<ImuFactor>(k.pre, gravity_), {kfs_[i - 1].pose, kfs_[i - 1].vel, kfs_[i - 1].bias, k.pose, k.vel},
                                sqrt_information(k.pre->covariance()));
  }
}

void SlidingWindow::add_gauge_priors(Kf& k, bool at_rest) {
  const InitOptions& io = o_.init;
  const SE3 T0 = values_.se3(k.pose);
  // r = Log(T0^-1 T) = [rho; theta] in the body frame; world-axis sigmas for the rotation:
  // theta_w = R0 theta_b, so L_theta = W R0 with W = diag(1/s_rp, 1/s_rp, 1/s_yaw).
  Eigen::MatrixXd L = Eigen::MatrixXd::Zero(6, 6);
  L.topLeftCorner(3, 3) = Mat3::Identity() / io.prior_position_sigma_m;
  const Mat3 R0 = T0.rotation_matrix();
  const double w[3] = {1.0 / io.prior_roll_pitch_sigma_rad, 1.0 / io.prior_roll_pitch_sigma_rad, 1.0 / io.prior_yaw_sigma_rad};
  for (int i = 0; i < 3; ++i) L.block(3 + i, 3, 1, 3) = w[i] * R0.row(i);
  k.priors.push_back(problem_.add_factor(std::make_shared<Se3PriorFactor>(T0), {k.pose}, L));
  Eigen::MatrixXd Lb = Eigen::MatrixXd::Zero(6, 6);
  for (int i = 0; i < 6; ++i) Lb(i, i) = 1.0 / (i < 3 ? io.prior_gyro_bias_sigma_rad_s : io.prior_accel_bias_sigma_m_s2);
  k.priors.push_back(problem_.add_factor(std::make_shared<VectorPriorFactor<6>>(values_.vector(k.bias)), {k.bias}, Lb));
  // Velocity: zero at rest; after a moving-start alignment its estimate, loosely (a window of one
  // keyframe has no other information on it).
  const double sv = at_rest ? io.prior_velocity_rest_sigma_m_s : io.prior_velocity_moving_sigma_m_s;
  k.priors.push_back(problem_.add_factor(std::make_shared<VectorPriorFactor<3>>(at_rest ? Vec3::Zero() : Vec3(values_.vector(k.vel))), {k.vel},
                                         Eigen::MatrixXd(Eigen::Matrix3d::Identity() / sv)));
}

bool SlidingWindow::add_observation(Lm& lm, const Kf& k, int feature, int cam) {
  const FeatureObservation& f = k.features[static_cast<std::size_t>(feature)];
  const Vec2 uv = cam == 0 ? f.px0 : f.px1;
  // A projection that fails (behind the camera) would make the whole BA fail at its start.
  const Vec3 p_c = T_w_c(k, cam).inverse() * values_.vector(lm.var);
  Vec2 proj;
  if (p_c.z() < o_.mapping.min_depth_m || !rig_->camera[cam]->project(p_c, &proj)) return false;
  auto factor = std::make_shared<ReprojectionFactor>(rig_->camera[cam], rig_->T_b_c[cam], uv);
  const solver::FactorId id = problem_.add_factor(factor, {k.pose, lm.var}, Eigen::MatrixXd::Identity(2, 2), huber_);
  lm.obs.push_back({k.seq, cam, id});
  learning::Observation ob;
  ob.t_ns = k.t_ns;
  ob.camera = cam;
  ob.uv = uv;
  ob.bearing_c = bearing_of(cam == 0 ? f.xy0 : f.xy1);
  ob.T_w_c = T_w_c(k, cam);
  ob.stereo = f.stereo;
  ob.quality = f.quality;
  lm.view.observations.push_back(ob);
  return true;
}

bool SlidingWindow::try_stereo_landmark(const Kf& k, int feature) {
  const FeatureObservation& f = k.features[static_cast<std::size_t>(feature)];
  const SE3 T0 = T_w_c(k, 0), T1 = T_w_c(k, 1);
  Vec3 p;
  TriangulationInfo info;
  if (!triangulate({T0, T1}, {bearing_of(f.xy0), bearing_of(f.xy1)}, &p, &info)) return false;
  if (info.min_depth < o_.mapping.min_depth_m || info.min_depth > o_.mapping.max_depth_m) return false;
  for (int c = 0; c < 2; ++c) {
    Vec2 uv;
    if (!rig_->camera[c]->project((c == 0 ? T0 : T1).inverse() * p, &uv)) return false;
    if ((uv - (c == 0 ? f.px0 : f.px1)).norm() > o_.mapping.stereo_max_error_px) return false;
  }
  Lm lm;
  lm.id = f.id;
  lm.var = values_.add_vector(p);
  problem_.set_eliminate(lm.var, true);
  lm.view.id = f.id;
  lm.view.p_w = p;
  auto [it, inserted] = lms_.emplace(f.id, std::move(lm));
  SULVIO_ASSERT(inserted, "landmark exists already");
  if (!add_observation(it->second, k, feature, 0) || !add_observation(it->second, k, feature, 1)) {
    remove_landmark(it);
    return false;
  }
  return true;
}

bool SlidingWindow::try_multiview_landmark(std::uint64_t id, Candidate& c) {
  if (c.kf.size() < 2) return false;
  std::vector<SE3> T;
  std::vector<Vec3> b;
  std::vector<const FeatureObservation*> fs;  // parallel to T and b
  for (std::size_t i = 0; i < c.kf.size(); ++i) {
    const Kf* k = keyframe(c.kf[i]);
    if (!k) continue;
    T.push_back(T_w_c(*k, 0));
    fs.push_back(&k->features[static_cast<std::size_t>(c.feature[i])]);
    b.push_back(bearing_of(fs.back()->xy0));
  }
  if (T.size() < 2) return false;
  Vec3 p;
  TriangulationInfo info;
  if (!triangulate(T, b, &p, &info)) return false;
  if (info.parallax_rad < o_.mapping.min_parallax_deg * M_PI / 180.0) return false;
  if (info.min_depth < o_.mapping.min_depth_m || info.min_depth > o_.mapping.max_depth_m) return false;
  for (std::size_t i = 0; i < T.size(); ++i) {
    Vec2 uv;
    if (!rig_->camera[0]->project(T[i].inverse() * p, &uv)) return false;
    if ((uv - fs[i]->px0).norm() > 2.0 * o_.mapping.stereo_max_error_px) return false;
  }
  Lm lm;
  lm.id = id;
  lm.var = values_.add_vector(p);
  problem_.set_eliminate(lm.var, true);
  lm.view.id = id;
  lm.view.p_w = p;
  auto [it, inserted] = lms_.emplace(id, std::move(lm));
  SULVIO_ASSERT(inserted, "landmark exists already");
  int added = 0;
  for (std::size_t i = 0; i < c.kf.size(); ++i) {
    const Kf* k = keyframe(c.kf[i]);
    if (!k) continue;
    added += add_observation(it->second, *k, c.feature[i], 0);
    if (k->features[static_cast<std::size_t>(c.feature[i])].stereo) added += add_observation(it->second, *k, c.feature[i], 1);
  }
  if (added < 2) {
    remove_landmark(it);
    return false;
  }
  return true;
}

void SlidingWindow::add_observations(Kf& k) {
  for (std::size_t i = 0; i < k.features.size(); ++i) {
    const FeatureObservation& f = k.features[i];
    const auto it = lms_.find(f.id);
    if (it != lms_.end()) {
      add_observation(it->second, k, static_cast<int>(i), 0);
      if (f.stereo) add_observation(it->second, k, static_cast<int>(i), 1);
      continue;
    }
    if (f.stereo && try_stereo_landmark(k, static_cast<int>(i))) {
      candidates_.erase(f.id);
      continue;
    }
    Candidate& c = candidates_[f.id];
    c.kf.push_back(k.seq);
    c.feature.push_back(static_cast<int>(i));
    if (try_multiview_landmark(f.id, c)) candidates_.erase(f.id);
  }
}

int SlidingWindow::CameraPoses::index_of(std::uint64_t kf) const {
  for (std::size_t i = 0; i < seq.size(); ++i)
    if (seq[i] == kf) return static_cast<int>(i);
  SULVIO_ASSERT(false, "an observation of a keyframe that is not in the window");
  return 0;
}

template <class F>
void SlidingWindow::for_each_landmark(F&& f) {
  // Two ahead: its node (address only, no load); one ahead: its arrays (that node came in during
  // the previous step).
  auto it = lms_.begin();
  auto ahead = it == lms_.end() ? it : std::next(it);
  for (; it != lms_.end(); ++it) {
    if (ahead != lms_.end()) {
      const Lm& a = ahead->second;
      __builtin_prefetch(a.obs.data());
      __builtin_prefetch(a.view.observations.data());
      ++ahead;
      if (ahead != lms_.end()) __builtin_prefetch(&ahead->second);
    }
    f(it->second);
  }
}

SlidingWindow::CameraPoses SlidingWindow::camera_poses() const {
  CameraPoses p;
  p.seq.reserve(kfs_.size());
  p.T_w_c.reserve(kfs_.size());
  for (const Kf& k : kfs_) {
    p.seq.push_back(k.seq);
    p.T_w_c.push_back({T_w_c(k, 0), T_w_c(k, 1)});
  }
  return p;
}

void SlidingWindow::refresh_view(const Lm& lm, const CameraPoses& poses, learning::Landmark* view) const {
  view->p_w = values_.vector(lm.var);
  for (std::size_t i = 0; i < lm.obs.size(); ++i) view->observations[i].T_w_c = poses.of(lm.obs[i].kf, lm.obs[i].cam);
}

double SlidingWindow::reweight() {
  const auto t0 = Clock::now();
  std::shared_lock<std::shared_mutex> lock(*learner_mutex_);
  const CameraPoses poses = camera_poses();
  std::vector<learning::Mat2> info;
  std::vector<solver::FactorId> ids;
  std::vector<Eigen::Matrix2d> sqrt_info;
  for_each_landmark([&](Lm& lm) {
    if (lm.obs.empty()) return;
    refresh_view(lm, poses, &lm.view);
    learner_->landmark_information(lm.view, *rig_, &info);
    SULVIO_ASSERT(info.size() == lm.obs.size(), "a learner's landmark_information() must give one information per observation");
    ids.resize(lm.obs.size());
    sqrt_info.resize(lm.obs.size());
    for (std::size_t i = 0; i < lm.obs.size(); ++i) {
      ids[i] = lm.obs[i].factor;
      sqrt_info[i] = detail::sqrt_of_information(info[i]);
    }
    problem_.set_sqrt_infos(ids, 2, sqrt_info.data()->data());
  });
  return ms_since(t0);
}

void SlidingWindow::remove_observation(Lm& lm, std::size_t i) {
  problem_.remove_factor(lm.obs[i].factor);
  lm.obs.erase(lm.obs.begin() + static_cast<std::ptrdiff_t>(i));
  lm.view.observations.erase(lm.view.observations.begin() + static_cast<std::ptrdiff_t>(i));
}

void SlidingWindow::remove_landmark(std::unordered_map<std::uint64_t, Lm>::iterator it) {
  for (const Obs& ob : it->second.obs) problem_.remove_factor(ob.factor);
  values_.remove(it->second.var);
  problem_.set_eliminate(it->second.var, false);
  lms_.erase(it);
}

bool SlidingWindow::observation_chi2(solver::FactorId f, double* chi2, Vec2* raw) const {
  if (const solver::LinearizedResidual lr = solver_->linearized_residual(f); lr && lr.dim == 2) {
    *chi2 = lr.squared_norm;
    if (raw) *raw = Vec2(lr.r[0], lr.r[1]);
    return true;  // a successful linearization has only finite residuals
  }
  return entry_chi2(problem_.factor(f), values_, chi2, raw);
}

int SlidingWindow::remove_outliers() {
  // Classify every observation first: the first removal changes the problem's structure, after
  // which the solver's residuals are no longer handed out.
  std::vector<std::pair<Lm*, std::size_t>> out;
  for (auto& [id, lm] : lms_) {
    for (std::size_t i = lm.obs.size(); i-- > 0;) {
      double chi2 = 0.0;
      if (!observation_chi2(lm.obs[i].factor, &chi2, nullptr) || chi2 > o_.mapping.chi2_threshold) out.emplace_back(&lm, i);
    }
  }
  for (const auto& [lm, i] : out) remove_observation(*lm, i);  // per landmark in decreasing index order
  prune_landmarks();
  return static_cast<int>(out.size());
}

void SlidingWindow::prune_landmarks() {
  for (auto it = lms_.begin(); it != lms_.end();) {
    // What is left must still fix the point: two keyframes, or both cameras of one.
    std::set<std::uint64_t> kfs;
    bool pair = false;
    std::set<std::pair<std::uint64_t, int>> seen;
    for (const Obs& ob : it->second.obs) {
      kfs.insert(ob.kf);
      seen.insert({ob.kf, ob.cam});
      pair |= seen.count({ob.kf, 1 - ob.cam}) > 0;
    }
    if (kfs.size() < 2 && !pair) {
      const auto next = std::next(it);
      remove_landmark(it);
      it = next;
    } else {
      ++it;
    }
  }
}

double SlidingWindow::learner_backward() {
  double covariance_ms = 0.0;
  if (!learner_->wants_updates()) return covariance_ms;
  learning::Window w;
  w.rig = rig_.get();
  for (const Kf& k : kfs_) w.keyframes.push_back({k.t_ns, values_.se3(k.pose)});
  std::vector<solver::VarId> vars;
  w.landmarks.reserve(lms_.size());
  const CameraPoses poses = camera_poses();  // in the order of kfs_: its index_of() is the keyframe's index in w
  std::vector<Lm*> owners;
  owners.reserve(lms_.size());
  // The views move into the window and back (no copy of the observation lists), also when something
  // throws in between; what only the backward pass fills is reset then, as the forward pass
  // documents it.
  struct Restore {
    std::vector<Lm*>& owners;
    learning::Window& w;
    ~Restore() {
      for (std::size_t i = 0; i < owners.size(); ++i) {
        learning::Landmark& v = owners[i]->view;
        v = std::move(w.landmarks[i]);
        v.covariance_w.setZero();
        v.has_covariance = false;
        for (learning::Observation& ob : v.observations) {
          ob.keyframe = -1;
          ob.inlier = true;
          ob.residual_px.setConstant(std::numeric_limits<double>::quiet_NaN());
        }
      }
    }
  } restore{owners, w};
  for_each_landmark([&](Lm& lm) {
    refresh_view(lm, poses, &lm.view);
    owners.push_back(&lm);
    w.landmarks.push_back(std::move(lm.view));
    learning::Landmark& v = w.landmarks.back();
    for (std::size_t i = 0; i < lm.obs.size(); ++i) {
      learning::Observation& ob = v.observations[i];
      ob.keyframe = poses.index_of(lm.obs[i].kf);
      double chi2 = 0.0;
      Vec2 r = Vec2::Zero();
      ob.inlier = observation_chi2(lm.obs[i].factor, &chi2, &r) && chi2 <= o_.mapping.chi2_threshold;
      ob.residual_px = r;
    }
    vars.push_back(lm.var);
  });
  if (learner_->wants_landmark_covariances()) {
    const auto t_cov = Clock::now();
    std::vector<Eigen::MatrixXd> covs;
    solver_->marginal_covariances(vars, &covs);
    covariance_ms += ms_since(t_cov);
    for (std::size_t i = 0; i < covs.size(); ++i) {
      if (covs[i].rows() != 3) continue;
      w.landmarks[i].covariance_w = covs[i];
      w.landmarks[i].has_covariance = true;
    }
  }
  std::unique_lock<std::shared_mutex> lock(*learner_mutex_);
  learner_->update(w);
  return covariance_ms;
}

void SlidingWindow::compute_diagnostics(WindowResult* res) {
  WindowDiagnostics* d = &res->diagnostics;
  d->keyframes = static_cast<int>(kfs_.size());
  d->landmarks = static_cast<int>(lms_.size());
  int obs = 0;
  for (const auto& [id, lm] : lms_) obs += static_cast<int>(lm.obs.size());
  d->observations = obs;
  d->t_oldest_ns = kfs_.front().t_ns;
  d->t_newest_ns = kfs_.back().t_ns;
  d->T_w_oldest = values_.se3(kfs_.front().pose);
  d->T_w_newest = values_.se3(kfs_.back().pose);
  // One factorization for the tracking prior (newest pose, velocity, biases) and, when asked, the
  // oldest pose with its cross-covariance to the newest.
  const Kf& kn = kfs_.back();
  std::vector<solver::VarId> vars = {kn.pose, kn.vel, kn.bias};
  const bool diag = o_.mapping.window_covariance && kfs_.size() >= 2;
  if (diag) vars.push_back(kfs_.front().pose);
  Eigen::MatrixXd C;
  if (!solver_->joint_marginal_covariance(vars, &C)) {
    res->events.push_back({kn.t_ns, EstimatorEvent::Level::kWarning, "window covariance unavailable (singular system)"});
    return;
  }
  res->newest_covariance = Eigen::Matrix<double, 15, 15>(C.topLeftCorner(15, 15));
  if (diag) {
    // Order [oldest pose; newest pose].
    d->covariance.topLeftCorner<6, 6>() = C.block(15, 15, 6, 6);
    d->covariance.topRightCorner<6, 6>() = C.block(15, 0, 6, 6);
    d->covariance.bottomLeftCorner<6, 6>() = C.block(0, 15, 6, 6);
    d->covariance.bottomRightCorner<6, 6>() = C.block(0, 0, 6, 6);
  }
}

std::shared_ptr<MarginalPrior> marginalize_factors(const solver::Problem& problem, const solver::Values& values,
                                                   const std::vector<solver::FactorId>& fold, const std::vector<solver::VarId>& marginalize,
                                                   const std::vector<solver::VarId>& landmarks, std::vector<solver::VarId>* kept) {
  // The folded factors over a copy of their variables, so that the window's own problem and its
  // solver's structure are untouched; the landmarks are eliminated by the solver's Schur complement.
  solver::Values sub;
  solver::Problem sp;
  std::unordered_map<solver::VarId, solver::VarId> to_sub;
  std::vector<solver::VarId> to_main;
  auto map_var = [&](solver::VarId v) {
    const auto it = to_sub.find(v);
    if (it != to_sub.end()) return it->second;
    const solver::VarId s = values.kind(v) == solver::VarKind::kSE3 ? sub.add_se3(values.se3(v)) : sub.add_vector(values.data(v), values.ambient_dim(v));
    to_sub[v] = s;
    if (to_main.size() <= static_cast<std::size_t>(s)) to_main.resize(static_cast<std::size_t>(s) + 1, -1);
    to_main[static_cast<std::size_t>(s)] = v;
    return s;
  };
  for (solver::FactorId f : fold) {
    const solver::FactorEntry& e = problem.factor(f);
    std::vector<solver::VarId> vars;
    for (solver::VarId v : e.vars) vars.push_back(map_var(v));
    sp.add_factor(e.factor, vars, e.sqrt_info, e.loss);
  }
  for (solver::VarId l : landmarks) {
    const auto it = to_sub.find(l);
    if (it != to_sub.end()) sp.set_eliminate(it->second);
  }
  solver::Solver s(sp, sub, solver::SolverOptions{});
  std::vector<solver::VarId> order;
  Eigen::MatrixXd H;
  Eigen::VectorXd b;
  if (!s.reduced_normal_equations(&order, &H, &b)) return nullptr;
  std::vector<MarginalizationVariable> mv;
  for (solver::VarId v : order) {
    MarginalizationVariable m;
    m.kind = sub.kind(v);
    m.x0.assign(sub.data(v), sub.data(v) + sub.ambient_dim(v));
    const solver::VarId main = to_main[static_cast<std::size_t>(v)];
    m.marginalize = std::find(marginalize.begin(), marginalize.end(), main) != marginalize.end();
    mv.push_back(std::move(m));
  }
  std::vector<int> kept_index;
  std::shared_ptr<MarginalPrior> prior = marginalize_information(mv, H, b, &kept_index);
  kept->clear();
  if (prior)
    for (int i : kept_index) kept->push_back(to_main[static_cast<std::size_t>(order[static_cast<std::size_t>(i)])]);
  return prior;
}

bool SlidingWindow::marginalize_oldest(std::vector<EstimatorEvent>* events) {
  Kf& k0 = kfs_.front();
  Kf& k1 = kfs_[1];
  const std::uint64_t newest = kfs_.back().seq;
  std::vector<solver::FactorId> fold;
  if (k1.imu >= 0) fold.push_back(k1.imu);
  if (k1.walk >= 0) fold.push_back(k1.walk);
  for (solver::FactorId f : k0.priors) fold.push_back(f);
  if (prior_ >= 0) fold.push_back(prior_);
  std::vector<std::uint64_t> marg_lms;
  for (auto& [id, lm] : lms_) {
    bool in_k0 = false, in_newest = false;
    std::set<std::uint64_t> kfs;
    for (const Obs& ob : lm.obs) {
      in_k0 |= ob.kf == k0.seq;
      in_newest |= ob.kf == newest;
      kfs.insert(ob.kf);
    }
    if (!in_k0) continue;
    if (o_.mapping.marginalize_ended_tracks && !in_newest && kfs.size() >= 2) {
      marg_lms.push_back(id);
      for (const Obs& ob : lm.obs) fold.push_back(ob.factor);
    } else {
      for (std::size_t i = lm.obs.size(); i-- > 0;)
        if (lm.obs[i].kf == k0.seq) remove_observation(lm, i);
    }
  }
  if (drop_prior_) {
    // Test hook: forget everything the oldest keyframe knew.
    for (solver::FactorId f : fold) problem_.remove_factor(f);
    prior_ = -1;
  } else {
    std::vector<solver::VarId> kept;
    const std::shared_ptr<MarginalPrior> prior =
        marginalize_factors(problem_, values_, fold, {k0.pose, k0.vel, k0.bias}, [&] {
          std::vector<solver::VarId> v;
          for (std::uint64_t id : marg_lms) v.push_back(lms_.at(id).var);
          return v;
        }(), &kept);
    for (solver::FactorId f : fold) problem_.remove_factor(f);
    prior_ = -1;
    if (prior) {
      prior_ = problem_.add_factor(prior, kept);
    } else {
      events->push_back({k0.t_ns, EstimatorEvent::Level::kWarning, "marginalization produced no prior (the window lost its gauge)"});
    }
  }
  for (std::uint64_t id : marg_lms) {
    Lm& lm = lms_.at(id);
    lm.obs.clear();  // their factors were folded (removed) above
    values_.remove(lm.var);
    problem_.set_eliminate(lm.var, false);
    lms_.erase(id);
  }
  values_.remove(k0.pose);
  values_.remove(k0.vel);
  values_.remove(k0.bias);
  for (auto it = candidates_.begin(); it != candidates_.end();) {
    Candidate& c = it->second;
    for (std::size_t i = c.kf.size(); i-- > 0;) {
      if (c.kf[i] == k0.seq) {
        c.kf.erase(c.kf.begin() + static_cast<std::ptrdiff_t>(i));
        c.feature.erase(c.feature.begin() + static_cast<std::ptrdiff_t>(i));
      }
    }
    it = c.kf.empty() ? candidates_.erase(it) : std::next(it);
  }
  k1.imu = k1.walk = -1;
  k1.pre.reset();
  kfs_.pop_front();
  prune_landmarks();  // landmarks that lost what fixed them
  return true;
}

const SlidingWindow::Kf* SlidingWindow::diverged(std::string* why) const {
  const MappingOptions& m = o_.mapping;
  char buf[128];
  auto beyond = [&](double x, double bound, const char* what, const char* unit) {
    if (!(bound > 0.0) || x <= bound) return false;
    std::snprintf(buf, sizeof buf, "%s %.2f %s (more than %.2f)", what, x, unit, bound);
    return true;
  };
  for (const Kf& kf : kfs_) {
    const Vec6 b = values_.vector(kf.bias);
    bool bad = false;
    if (!values_.vector(kf.vel).allFinite() || !values_.se3(kf.pose).translation().allFinite() || !b.allFinite()) {
      std::snprintf(buf, sizeof buf, "a state that is not finite");
      bad = true;
    } else {
      bad = beyond(values_.vector(kf.vel).norm(), m.divergence_speed_m_s, "speed", "m/s") ||
            beyond(b.tail<3>().norm(), m.divergence_accel_bias_m_s2, "accelerometer bias", "m/s^2") ||
            beyond(b.head<3>().norm(), m.divergence_gyro_bias_rad_s, "gyro bias", "rad/s");
    }
    if (bad) {
      if (why) *why = buf;
      return &kf;
    }
  }
  return nullptr;
}

std::shared_ptr<const MapSnapshot> SlidingWindow::snapshot() const {
  auto s = std::make_shared<MapSnapshot>();
  s->keyframe_seq = kfs_.back().seq;
  s->newest = state_of(kfs_.back());
  s->landmarks.reserve(lms_.size());
  const CameraPoses poses = camera_poses();
  for (const auto& [id, lm] : lms_) {
    learning::Landmark v = lm.view;
    refresh_view(lm, poses, &v);  // the solved position and camera poses, whether or not a backward pass ran
    s->landmarks.emplace(id, std::move(v));
  }
  for (const Kf& k : kfs_) s->keyframe_poses.emplace_back(k.seq, values_.se3(k.pose));
  return s;
}

WindowResult SlidingWindow::add_keyframe(const KeyframeInput& in) {
  WindowResult res;
  const auto t_start = Clock::now();
  SULVIO_ASSERT(in.first == kfs_.empty(), "the first keyframe of a window, and only it, has first set");
  Kf k;
  k.seq = in.seq;
  k.t_ns = in.initial.t_ns;
  k.features = in.features;
  k.pose = values_.add_se3(in.initial.T_w_b);
  k.vel = values_.add_vector(in.initial.v_w);
  Vec6 b;
  b << in.initial.b_g, in.initial.b_a;
  k.bias = values_.add_vector(b);
  for (solver::VarId v : {k.pose, k.vel, k.bias}) problem_.set_eliminate(v, false);
  if (!kfs_.empty()) add_imu_factors(k, kfs_.back(), in.imu);
  if (in.first) add_gauge_priors(k, in.at_rest);
  kfs_.push_back(std::move(k));
  add_observations(kfs_.back());
  reintegrate_if_needed();
  WindowDiagnostics& dg = res.diagnostics;
  dg.learner_forward_ms = reweight();
  dg.setup_ms = ms_since(t_start);
  auto t_phase = Clock::now();

  solver::SolverOptions so = solver_->options();
  so.max_iterations = o_.mapping.max_iterations;
  solver_->set_options(so);
  // A failed or diverged BA leaves the estimate it started from: finish() then hands out the last
  // good states, never those of a diverged solve.
  const std::vector<double> before = values_.raw();
  auto fail = [&](const std::string& why, int64_t t) {
    values_.set_raw(before);
    res.ok = false;
    res.events.push_back({t, EstimatorEvent::Level::kWarning, why});
    return res;
  };
  if (recorder_) {
    WindowRecordInfo info;
    info.keyframe_seq = kfs_.back().seq;
    info.t_ns = kfs_.back().t_ns;
    info.keyframes = static_cast<int>(kfs_.size());
    info.max_iterations = so.max_iterations;
    info.function_tolerance = so.function_tolerance;
    recorder_(info, problem_, values_);
  }
  solver::SolverSummary sum = solver_->solve();
  res.diagnostics.iterations = sum.iterations;
  if (!sum.usable()) return fail("window BA failed: " + sum.brief(), kfs_.back().t_ns);
  dg.solve_ms = ms_since(t_phase);
  t_phase = Clock::now();
  res.diagnostics.outliers_removed = remove_outliers();
  dg.outlier_ms = ms_since(t_phase);
  t_phase = Clock::now();
  if (res.diagnostics.outliers_removed > 0 && o_.mapping.refine_iterations > 0) {
    so.max_iterations = o_.mapping.refine_iterations;
    solver_->set_options(so);
    sum = solver_->solve();
    dg.solve_ms += ms_since(t_phase);
    res.diagnostics.iterations += sum.iterations;
    if (!sum.usable()) return fail("window BA failed after outlier removal: " + sum.brief(), kfs_.back().t_ns);
  }
  // A diverged window (a speed or a bias beyond MappingOptions' bounds) is a failure, not a state to
  // publish: the values go back to before the solve, and the estimator restarts.
  std::string why;
  if (const Kf* kf = diverged(&why)) {
    res.diverged = true;
    return fail("window BA diverged: " + why, kf->t_ns);
  }
  t_phase = Clock::now();
  double landmark_cov_ms = learner_backward();
  dg.learner_ms = ms_since(t_phase) - landmark_cov_ms;
  // Algorithm 2: what the backward pass learned weights the window again, solved again, learned from.
  // A round that fails or diverges is dropped: the window keeps the last good round's state.
  const int alternations = learner_->wants_updates() ? learner_->alternations() : 1;
  for (int a = 1; a < alternations; ++a) {
    const std::vector<double> good = values_.raw();
    dg.learner_forward_ms += reweight();
    t_phase = Clock::now();
    so.max_iterations = std::max(1, o_.mapping.refine_iterations);
    solver_->set_options(so);
    sum = solver_->solve();
    dg.solve_ms += ms_since(t_phase);
    res.diagnostics.iterations += sum.iterations;
    if (!sum.usable() || diverged()) {
      values_.set_raw(good);
      res.events.push_back({kfs_.back().t_ns, EstimatorEvent::Level::kWarning,
                            "learner alternation " + std::to_string(a + 1) + " failed (" + sum.brief() + "); the previous round's estimate is kept"});
      break;
    }
    t_phase = Clock::now();
    const double c = learner_backward();
    landmark_cov_ms += c;
    dg.learner_ms += ms_since(t_phase) - c;
    dg.alternations = a + 1;
  }
  t_phase = Clock::now();
  compute_diagnostics(&res);
  dg.covariance_ms = ms_since(t_phase) + landmark_cov_ms;
  res.diagnostics.ba_ms = ms_since(t_start);
  const auto t_marg = Clock::now();
  while (static_cast<int>(kfs_.size()) > o_.mapping.window_keyframes) {
    res.finished.push_back({kfs_.front().t_ns, state_of(kfs_.front())});
    marginalize_oldest(&res.events);
  }
  res.diagnostics.marginalization_ms = ms_since(t_marg);
  t_phase = Clock::now();
  res.snapshot = snapshot();
  dg.snapshot_ms = ms_since(t_phase);
  return res;
}

std::vector<FinishedKeyframe> SlidingWindow::finish() {
  std::vector<FinishedKeyframe> out;
  for (const Kf& k : kfs_) out.push_back({k.t_ns, state_of(k)});
  return out;
}

}  // namespace sulvio::estimator
