#include "bench/vio_window.hpp"

#include "bench/problem_runs.hpp"
#include "bench/run_common.hpp"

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

  // The window as a sulvio problem; each solver starts from a copy of these values.
  solver::Values values0;
  solver::Problem problem;
  for (std::size_t i = 0; i < w.vars.size(); ++i) {
    const int id = w.is_se3[i] ? values0.add_se3(load_se3(w.vars[i].data())) : values0.add_vector(w.vars[i].data(), static_cast<int>(w.vars[i].size()));
    if (w.is_landmark[i]) problem.set_eliminate(id);
  }
  for (const auto& f : w.factors) problem.add_factor(f.factor, f.vars, f.L);
  const solver::Problem pristine = problem;
  {  // sulvio
    solver::Values values = values0;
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
      solver::Values pose_values;
      solver::Problem pose_problem;
      const int id = pose_values.add_se3(T.plus(0.01 * Vec6::Ones()));
      for (const auto& [f, L] : obs) pose_problem.add_factor(f, {id}, L, loss);
      setup += solver::Solver(pose_problem, pose_values, so).solve().times.setup_s;
    }
    out.pose_only_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / reps;
    out.pose_only_setup_s = setup / reps;
  }
  // Ceres on the same factors (the problem before the removal above).
  out.ceres = run_ceres_problem(pristine, values0, o, "sparse_schur");
  out.ceres.solver = "ceres_analytic";
  return out;
}

}  // namespace sulvio::tools
