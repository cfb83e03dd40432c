#include "bench/vio_window.hpp"

#include "bench/run_common.hpp"

#include <ceres/ceres.h>

#include <chrono>
#include <random>

#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/core/calibration.hpp"
#include "sulvio/factors/priors.hpp"
#include "sulvio/factors/reprojection.hpp"
#include "sulvio/solver/solver.hpp"

namespace sulvio::tools {
namespace {

/// A smooth handheld-like motion (closed form; body rate by a central difference on SO3).
struct Motion {
  Vec3 p(double t) const { return Vec3(0.8 * std::sin(0.9 * t), 0.6 * std::cos(0.7 * t), 0.2 * std::sin(1.3 * t)); }
  Vec3 v(double t) const { return Vec3(0.72 * std::cos(0.9 * t), -0.42 * std::sin(0.7 * t), 0.26 * std::cos(1.3 * t)); }
  Vec3 a(double t) const { return Vec3(-0.648 * std::sin(0.9 * t), -0.294 * std::cos(0.7 * t), -0.338 * std::sin(1.3 * t)); }
  SO3 R(double t) const { return SO3::exp(Vec3(0.15 * std::sin(t), 0.1 * std::cos(0.8 * t), 0.4 * t)); }
  Vec3 gyro(double t) const {
    const double h = 1e-5;
    return (R(t - h).inverse() * R(t + h)).log() / (2.0 * h);
  }
  Vec3 accel(double t) const { return R(t).inverse() * (a(t) - default_gravity()); }
};

/// Ceres SE3 manifold on sulvio's storage [qx qy qz qw tx ty tz] with sulvio's right retraction.
/// The Plus Jacobian is the "lift" [I6; 0]: the adapter below hands Ceres tangent Jacobians padded
/// with a zero column, so that Ceres' product J_ambient * PlusJacobian is the tangent Jacobian.
class Se3Lift final : public ceres::Manifold {
 public:
  int AmbientSize() const override { return 7; }
  int TangentSize() const override { return 6; }
  bool Plus(const double* x, const double* delta, double* x_plus_delta) const override {
    store_se3(load_se3(x).plus(Eigen::Map<const Vec6>(delta)), x_plus_delta);
    return true;
  }
  bool PlusJacobian(const double*, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 7, 6, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.topRows<6>().setIdentity();
    return true;
  }
  bool Minus(const double* y, const double* x, double* y_minus_x) const override {
    Eigen::Map<Vec6> d(y_minus_x);
    d = load_se3(y).minus(load_se3(x));
    return true;
  }
  bool MinusJacobian(const double*, double* jacobian) const override {
    Eigen::Map<Eigen::Matrix<double, 6, 7, Eigen::RowMajor>> J(jacobian);
    J.setZero();
    J.leftCols<6>().setIdentity();
    return true;
  }
};

/// Any sulvio factor as a Ceres cost function, whitened by its square-root information.
class FactorCost final : public ceres::CostFunction {
 public:
  FactorCost(std::shared_ptr<const Factor> f, std::vector<bool> se3, Eigen::MatrixXd L)
      : f_(std::move(f)), se3_(std::move(se3)), L_(std::move(L)) {
    set_num_residuals(f_->residual_dim());
    for (std::size_t i = 0; i < se3_.size(); ++i) mutable_parameter_block_sizes()->push_back(se3_[i] ? 7 : f_->tangent_dim(static_cast<int>(i)));
  }
  bool Evaluate(const double* const* params, double* residuals, double** jacobians) const override {
    const int rd = f_->residual_dim();
    std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jt(se3_.size());
    std::vector<double*> jp(se3_.size(), nullptr);
    if (jacobians) {
      for (std::size_t i = 0; i < se3_.size(); ++i) {
        if (!jacobians[i]) continue;
        jt[i].resize(rd, f_->tangent_dim(static_cast<int>(i)));
        jp[i] = jt[i].data();
      }
    }
    Eigen::VectorXd r(rd);
    if (!f_->evaluate(params, r.data(), jacobians ? jp.data() : nullptr)) return false;
    Eigen::Map<Eigen::VectorXd>(residuals, rd) = L_ * r;
    if (jacobians) {
      for (std::size_t i = 0; i < se3_.size(); ++i) {
        if (!jacobians[i]) continue;
        const int amb = se3_[i] ? 7 : static_cast<int>(jt[i].cols());
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> J(jacobians[i], rd, amb);
        J.setZero();
        J.leftCols(jt[i].cols()) = L_ * jt[i];
      }
    }
    return true;
  }

 private:
  std::shared_ptr<const Factor> f_;
  std::vector<bool> se3_;
  Eigen::MatrixXd L_;
};

struct WindowProblem {
  // Variables (ambient storage) and their kinds; the factors over them.
  std::vector<std::vector<double>> vars;
  std::vector<bool> is_se3, is_landmark;
  struct F {
    std::shared_ptr<const Factor> factor;
    std::vector<int> vars;
    Eigen::MatrixXd L;
  };
  std::vector<F> factors;
  int observations = 0;
};

WindowProblem build(const VioWindowOptions& o) {
  const CameraCalibration c0 = load_euroc_camera(o.calibration / "cam0" / "sensor.yaml", "cam0");
  const CameraCalibration c1 = load_euroc_camera(o.calibration / "cam1" / "sensor.yaml", "cam1");
  const ImuNoise noise = load_euroc_imu(o.calibration / "imu0" / "sensor.yaml").noise;
  const Motion m;
  std::mt19937 g(o.seed);
  std::normal_distribution<double> n(0.0, 1.0);
  WindowProblem w;
  auto add = [&](std::vector<double> x, bool se3, bool lm) {
    w.vars.push_back(std::move(x));
    w.is_se3.push_back(se3);
    w.is_landmark.push_back(lm);
    return static_cast<int>(w.vars.size() - 1);
  };
  std::vector<int> pose, vel, bias;
  std::vector<SE3> truth;
  const Vec6 b_true = (Vec6() << 0.002, -0.001, 0.003, 0.05, -0.03, 0.08).finished();
  for (int k = 0; k < o.keyframes; ++k) {
    const double t = k * o.keyframe_dt_s;
    truth.emplace_back(m.R(t), m.p(t));
    std::vector<double> T(7);
    store_se3(k == 0 ? truth.back() : truth.back().plus(0.01 * Vec6(n(g), n(g), n(g), n(g), n(g), n(g))), T.data());
    pose.push_back(add(T, true, false));
    const Vec3 v = m.v(t) + (k == 0 ? Vec3::Zero() : Vec3(0.02 * n(g), 0.02 * n(g), 0.02 * n(g)));
    vel.push_back(add({v.x(), v.y(), v.z()}, false, false));
    bias.push_back(add(std::vector<double>(6, 0.0), false, false));
  }
  // Prior on the first state (gauge and bias scale).
  w.factors.push_back({std::make_shared<Se3PriorFactor>(truth[0]), {pose[0]}, 1e3 * Eigen::MatrixXd::Identity(6, 6)});
  w.factors.push_back({std::make_shared<VectorPriorFactor<3>>(m.v(0.0)), {vel[0]}, 1e2 * Eigen::MatrixXd::Identity(3, 3)});
  w.factors.push_back({std::make_shared<VectorPriorFactor<6>>(Vec6::Zero()), {bias[0]}, 10.0 * Eigen::MatrixXd::Identity(6, 6)});
  // IMU between keyframes, noise-free samples of the motion with the true biases added.
  for (int k = 0; k + 1 < o.keyframes; ++k) {
    auto pre = std::make_shared<ImuPreintegration>(Vec3::Zero(), Vec3::Zero(), noise);
    const int steps = static_cast<int>(std::lround(o.keyframe_dt_s * 200.0));
    const double dt = o.keyframe_dt_s / steps;
    for (int s = 0; s < steps; ++s) {
      const double t0 = k * o.keyframe_dt_s + s * dt, t1 = t0 + dt;
      pre->integrate(dt, m.gyro(t0) + b_true.head<3>(), m.accel(t0) + b_true.tail<3>(), m.gyro(t1) + b_true.head<3>(),
                     m.accel(t1) + b_true.tail<3>());
    }
    w.factors.push_back({std::make_shared<ImuFactor>(pre), {pose[static_cast<std::size_t>(k)], vel[static_cast<std::size_t>(k)],
                                                           bias[static_cast<std::size_t>(k)], pose[static_cast<std::size_t>(k + 1)],
                                                           vel[static_cast<std::size_t>(k + 1)]},
                         sqrt_information(pre->covariance())});
    w.factors.push_back({std::make_shared<BiasRandomWalkFactor>(), {bias[static_cast<std::size_t>(k)], bias[static_cast<std::size_t>(k + 1)]},
                         sqrt_information(BiasRandomWalkFactor::covariance(noise, o.keyframe_dt_s))});
  }
  // Landmarks in front of the rig, observed in both cameras where visible.
  for (int l = 0; l < o.landmarks; ++l) {
    const int k0 = static_cast<int>(std::uniform_int_distribution<int>(0, o.keyframes - 1)(g));
    const Vec3 X = truth[static_cast<std::size_t>(k0)] * c0.T_b_c * Vec3(1.5 * n(g), 1.0 * n(g), 2.0 + 4.0 * std::abs(n(g)));
    std::vector<WindowProblem::F> obs;
    const int id = static_cast<int>(w.vars.size());
    for (int k = 0; k < o.keyframes; ++k) {
      for (const CameraCalibration* c : {&c0, &c1}) {
        Vec2 uv;
        if (!c->model->project((truth[static_cast<std::size_t>(k)] * c->T_b_c).inverse() * X, &uv) || !c->model->in_image(uv, 2.0)) continue;
        // Per-observation information: anisotropic, correlated, different for every observation.
        const double sx = o.pixel_sigma * (0.7 + 0.6 * std::abs(n(g))), sy = o.pixel_sigma * (0.7 + 0.6 * std::abs(n(g)));
        Eigen::Matrix2d L;
        L << 1.0 / sx, 0.2 / sx, 0.0, 1.0 / sy;
        obs.push_back({std::make_shared<ReprojectionFactor>(c->model, c->T_b_c, uv + Vec2(sx * n(g), sy * n(g))),
                       {pose[static_cast<std::size_t>(k)], id}, Eigen::MatrixXd(L)});
      }
    }
    if (obs.size() < 3) continue;
    add({X.x() + 0.05 * n(g), X.y() + 0.05 * n(g), X.z() + 0.05 * n(g)}, false, true);
    w.observations += static_cast<int>(obs.size());
    for (auto& f : obs) w.factors.push_back(std::move(f));
  }
  return w;
}

}  // namespace

VioWindowRuns run_vio_window(const VioWindowOptions& window, const BalRunOptions& o) {
  const WindowProblem w = build(window);
  VioWindowRuns out;
  out.keyframes = window.keyframes;
  out.observations = w.observations;
  for (bool lm : w.is_landmark) out.landmarks += lm;

  {  // sulvio
    solver::Values values;
    solver::Problem problem;
    for (std::size_t i = 0; i < w.vars.size(); ++i) {
      const int id = w.is_se3[i] ? values.add_se3(load_se3(w.vars[i].data())) : values.add_vector(w.vars[i].data(), static_cast<int>(w.vars[i].size()));
      if (w.is_landmark[i]) problem.set_eliminate(id);
    }
    for (const auto& f : w.factors) problem.add_factor(f.factor, f.vars, f.L);
    solver::Solver s(problem, values, sulvio_options(o));
    out.sulvio = sulvio_run(s.solve(), o.threads);
    const solver::SolverSummary again = s.solve();
    out.resolve_setup_s = again.times.setup_s;
    out.resolve_total_s = again.times.total_s;
    out.resolve_iterations = again.iterations;
    // A new structure (one observation fewer, as after an outlier removal): the same Solver rebuilds.
    problem.remove_factor(static_cast<solver::FactorId>(problem.num_factors() - 1));
    out.new_structure_setup_s = s.solve().times.setup_s;
  }
  {  // Tracking: a pose-only problem per frame against the window's landmarks, seen from keyframe 0.
    const CameraCalibration c0 = load_euroc_camera(window.calibration / "cam0" / "sensor.yaml", "cam0");
    const CameraCalibration c1 = load_euroc_camera(window.calibration / "cam1" / "sensor.yaml", "cam1");
    const SE3 T = load_se3(w.vars[0].data());
    std::vector<std::pair<std::shared_ptr<const Factor>, Eigen::MatrixXd>> obs;
    for (std::size_t i = 0; i < w.vars.size(); ++i) {
      if (!w.is_landmark[i]) continue;
      const Vec3 X(w.vars[i][0], w.vars[i][1], w.vars[i][2]);
      for (const CameraCalibration* c : {&c0, &c1}) {
        Vec2 uv;
        if (!c->model->project((T * c->T_b_c).inverse() * X, &uv) || !c->model->in_image(uv, 2.0)) continue;
        obs.emplace_back(std::make_shared<PoseOnlyReprojectionFactor>(c->model, c->T_b_c, X, uv + Vec2(0.3, -0.2)),
                         Eigen::MatrixXd(Eigen::Matrix2d::Identity() / 0.7));
      }
    }
    out.pose_only_factors = static_cast<int>(obs.size());
    const auto loss = std::make_shared<solver::HuberLoss>(2.0);
    solver::SolverOptions so = sulvio_options(o);
    so.num_threads = 1;
    so.max_iterations = 10;
    const int reps = 200;
    const auto t0 = std::chrono::steady_clock::now();
    double setup = 0.0;
    for (int r = 0; r < reps; ++r) {
      solver::Values values;
      solver::Problem problem;
      const int id = values.add_se3(T.plus(0.01 * Vec6::Ones()));
      for (const auto& [f, L] : obs) problem.add_factor(f, {id}, L, loss);
      setup += solver::Solver(problem, values, so).solve().times.setup_s;
    }
    out.pose_only_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / reps;
    out.pose_only_setup_s = setup / reps;
  }
  {  // Ceres, same factors through the adapter
    std::vector<std::vector<double>> vars = w.vars;
    ceres::Problem problem;
    auto* ordering = new ceres::ParameterBlockOrdering;
    for (std::size_t i = 0; i < vars.size(); ++i) {
      problem.AddParameterBlock(vars[i].data(), static_cast<int>(vars[i].size()));
      if (w.is_se3[i]) problem.SetManifold(vars[i].data(), new Se3Lift);
      ordering->AddElementToGroup(vars[i].data(), w.is_landmark[i] ? 0 : 1);
    }
    for (const auto& f : w.factors) {
      std::vector<bool> se3;
      std::vector<double*> blocks;
      for (int v : f.vars) {
        se3.push_back(w.is_se3[static_cast<std::size_t>(v)]);
        blocks.push_back(vars[static_cast<std::size_t>(v)].data());
      }
      problem.AddResidualBlock(new FactorCost(f.factor, se3, f.L), nullptr, blocks);
    }
    ceres::Solver::Options opt;
    set_ceres_options(o, ordering, &opt);
    ceres::Solver::Summary s;
    ceres::Solve(opt, &problem, &s);
    out.ceres = ceres_run(s, "ceres_analytic", o.threads);
  }
  return out;
}

}  // namespace sulvio::tools
