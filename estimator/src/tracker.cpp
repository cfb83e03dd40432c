#include "sulvio/estimator/tracker.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <chrono>
#include <mutex>

#include "sulvio/core/assert.hpp"
#include "weights.hpp"
#include "sulvio/core/geometry.hpp"
#include "sulvio/core/time.hpp"
#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/factors/priors.hpp"
#include "sulvio/factors/reprojection.hpp"
#include "sulvio/solver/solver.hpp"

namespace sulvio::estimator {
Tracker::Tracker(const EstimatorOptions& options, std::shared_ptr<const learning::Rig> rig, const ImuNoise& noise,
                 const learning::UncertaintyLearner* learner, std::shared_mutex* learner_mutex)
    : o_(options),
      rig_(std::move(rig)),
      noise_(noise),
      gravity_(0.0, 0.0, -options.imu.gravity_m_s2),
      learner_(learner),
      learner_mutex_(learner_mutex),
      huber_(std::make_shared<solver::HuberLoss>(options.tracking.huber_px)) {
  focal_px_ = pixels_per_radian(*rig_->camera[0]);  // thresholds given in pixels, applied to angles
}

void Tracker::set_reference(std::uint64_t seq, const NavState& ref, const std::optional<Mat15>& covariance) {
  attach(seq, ref.T_w_b);
  Mat15 fallback = Mat15::Zero();
  fallback.topLeftCorner<9, 9>().setIdentity();
  restart_from(ref, covariance ? *covariance : fallback);
}

void Tracker::attach(std::uint64_t seq, const SE3& T_w_b) {
  kf_seq_ = seq;
  sent_[seq] = T_w_b;
  // Keep the record short: only keyframes a lagging map can still refer to.
  for (auto it = sent_.begin(); it != sent_.end();) it = it->first + 64 < seq ? sent_.erase(it) : std::next(it);
}

void Tracker::restart_from(const NavState& state, const Mat15& covariance) {
  ref_ = state;
  ref_cov_ = covariance;
  pre_ = std::make_unique<ImuPreintegration>(state.b_g, state.b_a, noise_);
  pre_end_ns_ = state.t_ns;
}

void Tracker::rebase(std::uint64_t seq, const NavState& state) {
  if (state.t_ns == ref_.t_ns) {
    attach(seq, state.T_w_b);  // the last tracked frame: already the reference, with its covariance
    return;
  }
  set_reference(seq, state, last_pred_cov_);
}

void Tracker::set_map(std::shared_ptr<const MapSnapshot> map, const std::optional<Mat15>& newest_covariance) {
  map_ = std::move(map);
  const auto kf = sent_.find(map_->keyframe_seq);
  if (kf == sent_.end()) return;
  const NavState& newest = map_->newest;
  const SE3 correction = newest.T_w_b * kf->second.inverse();
  // The keyframes sent after it were tracked in the uncorrected frame: they move with the reference,
  // so that the BA's result for them, which will contain this correction, is not applied twice; and
  // the keyframe's own record becomes the BA's pose, so that a second result for it moves nothing.
  for (auto& [seq, T] : sent_)
    if (seq > map_->keyframe_seq) T = correction * T;
  kf->second = newest.T_w_b;
  if (map_->keyframe_seq == kf_seq_ && ref_.t_ns == newest.t_ns) {
    // No frame tracked since the keyframe: the reference is the keyframe, as the BA solved it.
    restart_from(newest, newest_covariance ? *newest_covariance : ref_cov_);
    return;
  }
  ref_.T_w_b = correction * ref_.T_w_b;
  ref_.v_w = correction.so3() * ref_.v_w;
  ref_.b_g = newest.b_g;
  ref_.b_a = newest.b_a;
  if (newest_covariance) {
    // The keyframe's covariance at the reference's pose, T_ref = T_kf D: a right perturbation d of
    // the keyframe is Adj(D^-1) d of the reference (the IMU's own noise since is left out). As the
    // deterministic mode's reference, which is the keyframe itself, whatever the mapping's lag.
    Mat15 J = Mat15::Identity();
    J.topLeftCorner<6, 6>() = (newest.T_w_b.inverse() * ref_.T_w_b).inverse().adjoint();
    ref_cov_ = J * *newest_covariance * J.transpose();
  } else {
    // Its own covariance, the velocity's rotated with it (the pose's is in the body frame).
    Mat15 J = Mat15::Identity();
    J.block<3, 3>(6, 6) = correction.rotation_matrix();
    ref_cov_ = J * ref_cov_ * J.transpose();
  }
  if (pre_) pre_->reintegrate(ref_.b_g, ref_.b_a);
}

NavState Tracker::predict(int64_t t_ns, const ImuBuffer& imu, Mat15* covariance) {
  SULVIO_ASSERT(pre_ != nullptr, "tracking has no reference");
  if (t_ns > pre_end_ns_ && imu.covers(pre_end_ns_, t_ns)) {
    imu.integrate(pre_end_ns_, t_ns, pre_.get());
    pre_end_ns_ = t_ns;
  }
  const double dt = pre_->dt_s();
  const Mat3 Rk = ref_.T_w_b.rotation_matrix();
  NavState s = ref_;
  s.t_ns = t_ns;
  const SO3 R = ref_.T_w_b.so3() * pre_->delta_R();
  const Vec3 p = ref_.T_w_b.translation() + ref_.v_w * dt + 0.5 * gravity_ * dt * dt + Rk * pre_->delta_p();
  s.T_w_b = SE3(R, p);
  s.v_w = ref_.v_w + gravity_ * dt + Rk * pre_->delta_v();
  if (covariance) {
    // State [rho; theta; v; b_g; b_a] (15), of the prediction and of the reference; preintegration
    // noise [theta; v; p] (9). The biases are constant over the interval but for their random walk.
    const Mat3 Rj_t = R.matrix().transpose();
    Mat15 A = Mat15::Zero();
    A.block<3, 3>(0, 0) = Rj_t * Rk;
    A.block<3, 3>(0, 3) = -Rj_t * Rk * hat(pre_->delta_p());
    A.block<3, 3>(0, 6) = Rj_t * dt;
    A.block<3, 3>(0, 9) = Rj_t * Rk * pre_->d_p_d_bg();
    A.block<3, 3>(0, 12) = Rj_t * Rk * pre_->d_p_d_ba();
    A.block<3, 3>(3, 3) = pre_->delta_R().matrix().transpose();
    A.block<3, 3>(3, 9) = pre_->d_R_d_bg();
    A.block<3, 3>(6, 3) = -Rk * hat(pre_->delta_v());
    A.block<3, 3>(6, 6) = Mat3::Identity();
    A.block<3, 3>(6, 9) = Rk * pre_->d_v_d_bg();
    A.block<3, 3>(6, 12) = Rk * pre_->d_v_d_ba();
    A.bottomRightCorner<6, 6>().setIdentity();
    Eigen::Matrix<double, 15, 9> B = Eigen::Matrix<double, 15, 9>::Zero();
    B.block<3, 3>(0, 6) = Rj_t * Rk;  // n_p
    B.block<3, 3>(3, 0) = Mat3::Identity();  // n_theta
    B.block<3, 3>(6, 3) = Rk;  // n_v
    *covariance = A * ref_cov_ * A.transpose() + B * pre_->covariance() * B.transpose();
    covariance->block<3, 3>(9, 9).diagonal().array() += noise_.gyro_random_walk * noise_.gyro_random_walk * dt;
    covariance->block<3, 3>(12, 12).diagonal().array() += noise_.accel_random_walk * noise_.accel_random_walk * dt;
    *covariance = 0.5 * (*covariance + covariance->transpose());
  }
  return s;
}

bool Tracker::optimize(int64_t t_ns, const std::vector<Match>& matches, const SE3& T_pred, const Eigen::Matrix<double, 6, 6>& cov_T, SE3* T,
                       std::vector<std::uint64_t>* inlier_ids, int* inliers, Eigen::Matrix<double, 6, 6>* cov_post) {
  solver::Values values;
  solver::Problem problem;
  const solver::VarId pose = values.add_se3(*T);
  problem.add_factor(std::make_shared<Se3PriorFactor>(T_pred), {pose}, sqrt_information(cov_T));
  struct Entry {
    solver::FactorId id;
    std::size_t match;
  };
  std::vector<Entry> entries;
  {
    // The observations first, then the learner's information for all of them in one timed pass, then
    // the factors: timing each call alone would cost as much as a uniform learner's call.
    struct Pending {
      std::size_t match;
      int cam;
      learning::Observation ob;
    };
    std::vector<Pending> pending;
    pending.reserve(2 * matches.size());
    for (std::size_t m = 0; m < matches.size(); ++m) {
      const FeatureObservation& f = *matches[m].f;
      for (int cam = 0; cam < (f.stereo ? 2 : 1); ++cam) {
        const SE3 T_w_c = *T * rig_->T_b_c[cam];
        const Vec3 p_c = T_w_c.inverse() * matches[m].lm->p_w;
        Vec2 uv;
        if (p_c.z() < o_.mapping.min_depth_m || !rig_->camera[cam]->project(p_c, &uv)) continue;
        learning::Observation ob;
        ob.t_ns = t_ns;
        ob.camera = cam;
        ob.uv = cam == 0 ? f.px0 : f.px1;
        const Vec2 xy = cam == 0 ? f.xy0 : f.xy1;
        ob.bearing_c = Vec3(xy.x(), xy.y(), 1.0).normalized();
        ob.T_w_c = T_w_c;
        ob.stereo = f.stereo;
        ob.quality = f.quality;
        pending.push_back({m, cam, std::move(ob)});
      }
    }
    std::vector<Eigen::Matrix2d> info(pending.size());
    {
      std::shared_lock<std::shared_mutex> lock(*learner_mutex_);
      const auto t_learner = std::chrono::steady_clock::now();
      for (std::size_t k = 0; k < pending.size(); ++k) {
        const Pending& p = pending[k];
        info[k] = learner_->information({*matches[p.match].lm, p.ob, p.ob.T_w_c, *rig_->camera[p.cam], rig_.get()});
      }
      learner_ms_ += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_learner).count();
    }
    for (std::size_t k = 0; k < pending.size(); ++k) {
      const Pending& p = pending[k];
      const solver::FactorId id = problem.add_factor(
          std::make_shared<PoseOnlyReprojectionFactor>(rig_->camera[p.cam], rig_->T_b_c[p.cam], matches[p.match].lm->p_w, p.ob.uv), {pose},
          detail::sqrt_of_information(info[k]), huber_);
      entries.push_back({id, p.match});
    }
  }
  solver::SolverOptions so;
  so.max_iterations = o_.tracking.max_iterations;
  solver::Solver solver(problem, values, so);
  // Solve, gate, and solve again if the gate removed anything (two gating rounds at most).
  for (int round = 0; round < 3; ++round) {
    const solver::SolverSummary s = solver.solve();
    if (!s.usable()) return false;
    if (round == 2) break;
    // chi^2 gate on the plain whitened residual.
    int removed = 0;
    for (auto& e : entries) {
      if (e.id < 0) continue;
      const solver::FactorEntry& fe = problem.factor(e.id);
      const double* params[1] = {values.data(pose)};
      Vec2 r;
      const bool ok = fe.factor->evaluate(params, r.data(), nullptr);
      if (!ok || (Eigen::Matrix2d(fe.sqrt_info) * r).squaredNorm() > o_.tracking.chi2_threshold) {
        problem.remove_factor(e.id);
        e.id = -1;
        ++removed;
      }
    }
    if (removed == 0) break;
  }
  *T = values.se3(pose);
  if (cov_post) {
    // Without it (a singular system, which the prior should prevent) the solve taught nothing.
    Eigen::MatrixXd C;
    *cov_post = solver.marginal_covariance(pose, &C) && C.allFinite() ? Eigen::Matrix<double, 6, 6>(0.5 * (C + C.transpose())) : cov_T;
  }
  inlier_ids->clear();
  *inliers = 0;
  for (const auto& e : entries) {
    if (e.id < 0) continue;
    ++*inliers;
    const std::uint64_t id = matches[e.match].f->id;
    if (inlier_ids->empty() || inlier_ids->back() != id) inlier_ids->push_back(id);
  }
  return true;
}

TrackingOutput Tracker::track(int64_t t_ns, const std::vector<FeatureObservation>& features, const ImuBuffer& imu) {
  TrackingOutput out;
  learner_ms_ = 0.0;
  Mat15 P;
  const NavState pred = predict(t_ns, imu, &P);
  last_pred_cov_ = P;
  out.state = pred;
  if (!map_) return out;
  std::vector<Match> matches;
  for (const FeatureObservation& f : features) {
    const auto it = map_->landmarks.find(f.id);
    if (it != map_->landmarks.end()) matches.push_back({&it->second, &f});
  }
  out.matched = static_cast<int>(matches.size());
  const Eigen::Matrix<double, 6, 6> P_T = P.topLeftCorner<6, 6>();
  SE3 T = pred.T_w_b;
  int inliers = 0;
  // Past the horizon this frame becomes the reference: only then are its covariances needed.
  const bool new_reference = dt_s(ref_.t_ns, t_ns) > o_.tracking.reference_horizon_s;
  Eigen::Matrix<double, 6, 6> S_T;
  Eigen::Matrix<double, 6, 6>* S_T_wanted = new_reference ? &S_T : nullptr;
  bool ok = optimize(t_ns, matches, pred.T_w_b, P_T, &T, &out.inlier_ids, &inliers, S_T_wanted) && inliers >= o_.tracking.min_inliers;
  if (!ok && matches.size() >= 6) {
    // Re-localize: P3P RANSAC on cam0 bearings, the predicted rotation as a prior.
    std::vector<Vec3> pw, bc;
    for (const Match& m : matches) {
      pw.push_back(m.lm->p_w);
      bc.push_back(Vec3(m.f->xy0.x(), m.f->xy0.y(), 1.0).normalized());
    }
    PnpOptions po;
    po.threshold_rad = o_.tracking.ransac_threshold_px / focal_px_;
    po.min_inliers = o_.tracking.min_inliers;
    const SE3 T_b_c0 = rig_->T_b_c[0];
    po.rotation_prior = (pred.T_w_b * T_b_c0).so3().inverse();
    po.prior_max_angle_rad = 0.2;
    PnpResult pr;
    if (pnp_ransac(pw, bc, po, &pr)) {
      T = pr.T_c_w.inverse() * T_b_c0.inverse();
      // The prediction failed: a weak prior around the RANSAC pose, so the vision decides.
      ok = optimize(t_ns, matches, T, 100.0 * P_T + 1e-4 * Eigen::Matrix<double, 6, 6>::Identity(), &T, &out.inlier_ids, &inliers, S_T_wanted) &&
           inliers >= o_.tracking.min_inliers;
      out.relocalized = ok;
    }
  }
  out.inliers = inliers;
  out.learner_ms = learner_ms_;
  if (!ok) return out;  // the reference stays: the next prediction starts from it again
  out.ok = true;
  out.state.T_w_b = T;
  Mat15 cov = P;
  bool conditioned = false;
  const Eigen::LDLT<Eigen::Matrix<double, 6, 6>> ldlt(P_T);
  if (ldlt.info() == Eigen::Success && !out.relocalized) {
    // The rest of the state by conditioning on the pose: x = x^ + G d, G = P_xT P_TT^-1,
    // d = Log(T^^-1 T); P+ = P - G (P_TT - S_TT) G'.
    const Eigen::Matrix<double, 15, 6> G = ldlt.solve(P.topRows<6>()).transpose();
    const Eigen::Matrix<double, 15, 1> dx = G * T.minus(pred.T_w_b);
    if (dx.allFinite() && G.allFinite()) {
      out.state.v_w = pred.v_w + dx.segment<3>(6);
      out.state.b_g = pred.b_g + dx.segment<3>(9);
      out.state.b_a = pred.b_a + dx.segment<3>(12);
      if (new_reference) cov = P - G * (P_T - S_T) * G.transpose();
      conditioned = true;
    }
  }
  if (!new_reference) return out;  // the reference (the keyframe, or a frame within the horizon) stays
  if (!conditioned) {
    // Re-localized (or no usable gain): the pose from the vision alone, the rest of the prediction
    // as it was, uncorrelated with it.
    cov.topRows<6>().setZero();
    cov.leftCols<6>().setZero();
  }
  cov.topLeftCorner<6, 6>() = S_T;
  restart_from(out.state, 0.5 * (cov + cov.transpose()));
  return out;
}

}  // namespace sulvio::estimator
