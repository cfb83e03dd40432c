// Reprojection and prior factors: numeric Jacobians through the real EuRoC rig, validity, and a
// stereo window solved by the solver with per-observation information back to the truth.
#include <random>

#include "common/numeric.hpp"
#include "sulvio/core/calibration.hpp"
#include "sulvio/factors/priors.hpp"
#include "sulvio/factors/reprojection.hpp"
#include "sulvio/solver/solver.hpp"

using namespace sulvio;

namespace {
const std::filesystem::path kCalib = std::filesystem::path(SULVIO_DATA_DIR) / "euroc" / "calibration" / "mav0";

template <int N, typename F>
Eigen::MatrixXd numeric_pose(F&& f, const SE3& T) {
  return test::numeric_jacobian<N, 6>([&](const Vec6& d) {
    double p[7];
    store_se3(T.plus(d), p);
    return f(p);
  });
}
}  // namespace

TEST_CASE("Reprojection factor Jacobians match numeric differentiation", "[factors][reprojection]") {
  // EuRoC's cam1 as calibrated (radtan), and the same intrinsics and extrinsic with an equidistant
  // (Kannala-Brandt) lens.
  const CameraCalibration radtan = load_euroc_camera(kCalib / "cam1/sensor.yaml", "cam1");
  CameraCalibration equi = radtan;
  equi.model = std::make_shared<PinholeCamera>(752, 480, Vec4(457.587, 456.134, 379.999, 255.238), DistortionModel::kEquidistant,
                                               Vec4(-0.0128, 0.0028, -0.0009, 0.0002));
  const bool equidistant = GENERATE(false, true);
  const CameraCalibration& cam = equidistant ? equi : radtan;
  INFO("camera model " << (equidistant ? "equidistant" : "radtan"));
  std::mt19937 g(2);
  std::normal_distribution<double> n(0.0, 1.0);
  int checked = 0;
  for (double angle : {0.0, 1e-7, 0.5, 3.0}) {
    for (int trial = 0; trial < 6; ++trial) {
      const SE3 T_w_b(SO3::exp(angle * Vec3(n(g), n(g), n(g)).normalized()), Vec3(n(g), n(g), n(g)));
      const Vec3 p_c(0.8 * n(g), 0.5 * n(g), 2.0 + std::abs(n(g)));
      const Vec3 X = T_w_b * cam.T_b_c * p_c;
      const ReprojectionFactor f(cam.model, cam.T_b_c, Vec2(300, 200));
      double pose[7];
      store_se3(T_w_b, pose);
      const double* params[2] = {pose, X.data()};
      Vec2 r;
      Eigen::Matrix<double, 2, 6, Eigen::RowMajor> JT;
      Eigen::Matrix<double, 2, 3, Eigen::RowMajor> JX;
      double* jac[2] = {JT.data(), JX.data()};
      if (!f.evaluate(params, r.data(), jac)) continue;  // outside the valid model
      ++checked;
      const Eigen::MatrixXd nT = numeric_pose<2>([&](const double* p) {
        const double* q[2] = {p, X.data()};
        Vec2 r2 = Vec2::Zero();
        REQUIRE(f.evaluate(q, r2.data(), nullptr));
        return Vec2(r2 - r);
      }, T_w_b);
      const auto nX = test::numeric_jacobian<2, 3>([&](const Vec3& d) {
        const Vec3 X2 = X + d;
        const double* q[2] = {pose, X2.data()};
        Vec2 r2 = Vec2::Zero();
        REQUIRE(f.evaluate(q, r2.data(), nullptr));
        return Vec2(r2 - r);
      });
      CHECK_MATRIX_CLOSE(Eigen::MatrixXd(JT), nT, 1e-5);
      CHECK_MATRIX_CLOSE(Eigen::MatrixXd(JX), Eigen::MatrixXd(nX), 1e-5);
      // The pose-only variant is the same residual and pose Jacobian.
      const PoseOnlyReprojectionFactor po(cam.model, cam.T_b_c, X, Vec2(300, 200));
      Vec2 r_po;
      Eigen::Matrix<double, 2, 6, Eigen::RowMajor> J_po;
      double* jpo[1] = {J_po.data()};
      const double* ppo[1] = {pose};
      REQUIRE(po.evaluate(ppo, r_po.data(), jpo));
      CHECK((r_po - r).norm() < 1e-12);
      CHECK_MATRIX_CLOSE(Eigen::MatrixXd(J_po), Eigen::MatrixXd(JT), 1e-12);
      // Behind the camera: false.
      const Vec3 behind = T_w_b * cam.T_b_c * Vec3(p_c.x(), p_c.y(), -p_c.z());
      const double* pb[2] = {pose, behind.data()};
      CHECK_FALSE(f.evaluate(pb, r.data(), nullptr));
    }
  }
  CHECK(checked >= 20);
}

TEST_CASE("Priors: residuals and Jacobians", "[factors][prior]") {
  const SE3 T0(SO3::exp(Vec3(0.3, -0.2, 2.5)), Vec3(1, 2, 3));
  const SE3 T = T0 * SE3::exp((Vec6() << 0.1, -0.2, 0.05, 0.2, 0.1, -0.3).finished());
  const Se3PriorFactor f(T0);
  double p[7];
  store_se3(T, p);
  const double* params[1] = {p};
  Vec6 r;
  Eigen::Matrix<double, 6, 6, Eigen::RowMajor> J;
  double* jac[1] = {J.data()};
  REQUIRE(f.evaluate(params, r.data(), jac));
  CHECK((r - (Vec6() << 0.1, -0.2, 0.05, 0.2, 0.1, -0.3).finished()).norm() < 1e-12);
  const Eigen::MatrixXd nJ = numeric_pose<6>([&](const double* q) {
    const double* pp[1] = {q};
    Vec6 r2 = Vec6::Zero();
    REQUIRE(f.evaluate(pp, r2.data(), nullptr));
    return Vec6(r2 - r);
  }, T);
  CHECK_MATRIX_CLOSE(Eigen::MatrixXd(J), nJ, 1e-6);
  const VectorPriorFactor<3> v(Vec3(1, 2, 3));
  const Vec3 x(2, 2, 2);
  const double* pv[1] = {x.data()};
  Vec3 rv;
  Eigen::Matrix3d Jv;
  double* jv[1] = {Jv.data()};
  REQUIRE(v.evaluate(pv, rv.data(), jv));
  CHECK(rv == Vec3(1, 0, -1));
  CHECK(Jv == Mat3::Identity());
}

TEST_CASE("A stereo window with per-observation information converges to the truth", "[factors][reprojection][solver]") {
  const CameraCalibration c0 = load_euroc_camera(kCalib / "cam0/sensor.yaml", "cam0");
  const CameraCalibration c1 = load_euroc_camera(kCalib / "cam1/sensor.yaml", "cam1");
  std::mt19937 g(9);
  std::normal_distribution<double> n(0.0, 1.0);
  solver::Values values;
  solver::Problem problem;
  std::vector<SE3> poses;
  std::vector<solver::VarId> pose_ids;
  for (int i = 0; i < 4; ++i) {
    poses.emplace_back(SO3::exp(Vec3(0.02 * i, -0.01 * i, 0.05 * i)), Vec3(0.15 * i, 0.05 * i, 0.0));
    pose_ids.push_back(values.add_se3(i == 0 ? poses[0] : poses.back().plus(0.02 * Vec6::Random())));
  }
  values.set_constant(pose_ids[0]);
  std::vector<Vec3> points;
  std::vector<solver::VarId> point_ids;
  int obs = 0;
  std::vector<int> seen;
  for (int k = 0; k < 80; ++k) {
    seen.push_back(0);
    // Points in front of the rig: camera z is roughly body x for EuRoC's cam0 (T_BS).
    const Vec3 X = poses[0] * c0.T_b_c * Vec3(1.2 * n(g), 0.8 * n(g), 3.0 + std::abs(2.0 * n(g)));
    points.push_back(X);
    point_ids.push_back(values.add_vector(X + 0.05 * Vec3(n(g), n(g), n(g))));
    problem.set_eliminate(point_ids.back());
    for (int i = 0; i < 4; ++i) {
      for (const CameraCalibration* c : {&c0, &c1}) {
        const Vec3 pc = (poses[static_cast<std::size_t>(i)] * c->T_b_c).inverse() * X;
        Vec2 uv;
        if (!c->model->project(pc, &uv) || !c->model->in_image(uv)) continue;
        // Per-observation information: a full 2x2 (anisotropic, correlated) square root.
        Eigen::Matrix2d L;
        L << 1.0 / (0.5 + 0.01 * k), 0.1, 0.0, 1.0 / (0.8 + 0.005 * k);
        problem.add_factor(std::make_shared<ReprojectionFactor>(c->model, c->T_b_c, uv),
                           {pose_ids[static_cast<std::size_t>(i)], point_ids.back()}, L);
        ++obs;
        ++seen.back();
      }
    }
  }
  REQUIRE(obs > 400);
  solver::SolverOptions opt;
  opt.function_tolerance = 0.0;
  opt.parameter_tolerance = 1e-14;
  solver::Solver s(problem, values, opt);
  const solver::SolverSummary sum = s.solve();
  INFO(sum.brief());
  CHECK(sum.final_cost < 1e-16);
  for (int i = 1; i < 4; ++i) CHECK(values.se3(pose_ids[static_cast<std::size_t>(i)]).minus(poses[static_cast<std::size_t>(i)]).norm() < 1e-8);
  // Points outside every view keep their start (LM damping): only observed ones are determined.
  int checked = 0;
  for (std::size_t k = 0; k < points.size(); ++k) {
    if (seen[k] < 2) continue;
    ++checked;
    CHECK((values.vector(point_ids[k]) - points[k]).norm() < 1e-7);
  }
  CHECK(checked > 40);
}
