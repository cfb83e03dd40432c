// Marginalization: the square-root prior equals the dense marginal (covariance-form inverse) to 1e-9,
// its linear model is exact, and its Jacobian matches numeric differentiation away from x0.
#include <Eigen/Eigenvalues>
#include <random>

#include "common/numeric.hpp"
#include "sulvio/factors/imu_factor.hpp"
#include "sulvio/factors/marginalization.hpp"
#include "sulvio/core/calibration.hpp"
#include "sulvio/factors/priors.hpp"
#include "sulvio/factors/reprojection.hpp"
#include "sulvio/solver/solver.hpp"

using namespace sulvio;

namespace {
const std::filesystem::path kCalib = std::filesystem::path(SULVIO_DATA_DIR) / "euroc" / "calibration" / "mav0";

MarginalizationVariable se3_var(const SE3& T, bool marg) {
  MarginalizationVariable v;
  v.kind = VarKind::kSE3;
  v.x0.resize(7);
  store_se3(T, v.x0.data());
  v.marginalize = marg;
  return v;
}
MarginalizationVariable vec_var(const Eigen::VectorXd& x, bool marg) {
  MarginalizationVariable v;
  v.x0.assign(x.data(), x.data() + x.size());
  v.marginalize = marg;
  return v;
}

struct Window {
  std::vector<MarginalizationVariable> vars;
  std::vector<MarginalizationFactor> factors;
};

/// Two IMU states with biases and 12 landmarks seen from both, priors on the first state.
Window make_window() {
  std::mt19937 g(4);
  std::normal_distribution<double> n(0.0, 1.0);
  const CameraCalibration cam = load_euroc_camera(kCalib / "cam0/sensor.yaml", "cam0");
  const ImuNoise noise{1.6968e-04, 2.0e-3, 1.9393e-05, 3.0e-3};
  auto pre = std::make_shared<ImuPreintegration>(Vec3(0.001, -0.002, 0.003), Vec3(0.02, 0.01, -0.03), noise);
  for (int k = 0; k < 40; ++k) {
    pre->integrate(0.005, Vec3(0.1, -0.2, 0.3) + 0.01 * Vec3(n(g), n(g), n(g)), Vec3(0.2, 0.1, 9.81),
                   Vec3(0.1, -0.2, 0.3), Vec3(0.25, 0.1, 9.8));
  }
  const SE3 T0(SO3::exp(Vec3(0.1, 0.2, -0.3)), Vec3(0.5, -0.2, 1.0));
  const SE3 T1 = T0 * SE3(SO3::exp(Vec3(0.02, -0.04, 0.06)), Vec3(0.1, 0.05, 0.02));
  Window w;
  w.vars.push_back(se3_var(T0.plus(0.01 * Vec6::Random()), true));
  w.vars.push_back(vec_var(Vec3(0.3, -0.1, 0.05), true));
  Vec6 b0;
  b0 << 0.001, -0.002, 0.003, 0.02, 0.01, -0.03;
  w.vars.push_back(vec_var(b0 + 1e-3 * Vec6::Random(), true));
  w.vars.push_back(se3_var(T1, false));
  w.vars.push_back(vec_var(Vec3(0.31, -0.09, 0.06), false));
  w.vars.push_back(vec_var(b0, false));
  std::vector<Vec3> points;
  for (int k = 0; k < 12; ++k) {
    const Vec3 X = T0 * cam.T_b_c * Vec3(0.8 * n(g), 0.6 * n(g), 3.0 + std::abs(n(g)));
    w.vars.push_back(vec_var(X + 0.01 * Vec3(n(g), n(g), n(g)), false));
    points.push_back(X);
  }
  w.factors.push_back({std::make_shared<Se3PriorFactor>(T0), {0}, 100.0 * Eigen::MatrixXd::Identity(6, 6)});
  w.factors.push_back({std::make_shared<VectorPriorFactor<3>>(Vec3(0.3, -0.1, 0.05)), {1}, 10.0 * Eigen::MatrixXd::Identity(3, 3)});
  w.factors.push_back({std::make_shared<VectorPriorFactor<6>>(b0), {2}, 100.0 * Eigen::MatrixXd::Identity(6, 6)});
  w.factors.push_back({std::make_shared<ImuFactor>(pre), {0, 1, 2, 3, 4}, sqrt_information(pre->covariance())});
  w.factors.push_back({std::make_shared<BiasRandomWalkFactor>(), {2, 5}, sqrt_information(BiasRandomWalkFactor::covariance(noise, 0.2))});
  for (int k = 0; k < 12; ++k) {
    for (int pose : {0, 3}) {
      const SE3 T = pose == 0 ? T0 : T1;
      Vec2 uv;
      REQUIRE(cam.model->project((T * cam.T_b_c).inverse() * points[static_cast<std::size_t>(k)], &uv));
      w.factors.push_back({std::make_shared<ReprojectionFactor>(cam.model, cam.T_b_c, uv + Vec2(0.3, -0.2)), {pose, 6 + k},
                           Eigen::MatrixXd::Identity(2, 2) / 1.5});
    }
  }
  return w;
}

/// Dense H and b over all variables (columns in list order), assembled here independently.
void dense_system(const Window& w, Eigen::MatrixXd* H, Eigen::VectorXd* b, std::vector<int>* col) {
  int n = 0;
  for (const auto& v : w.vars) col->push_back(n), n += v.tangent_dim();
  H->setZero(n, n);
  b->setZero(n);
  for (const auto& f : w.factors) {
    const int rd = f.factor->residual_dim();
    Eigen::MatrixXd J = Eigen::MatrixXd::Zero(rd, n);
    std::vector<const double*> p;
    std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jk;
    std::vector<double*> jp;
    for (int v : f.vars) {
      p.push_back(w.vars[static_cast<std::size_t>(v)].x0.data());
      jk.emplace_back(rd, w.vars[static_cast<std::size_t>(v)].tangent_dim());
    }
    for (auto& j : jk) jp.push_back(j.data());
    Eigen::VectorXd r(rd);
    REQUIRE(f.factor->evaluate(p.data(), r.data(), jp.data()));
    for (std::size_t k = 0; k < f.vars.size(); ++k) J.middleCols((*col)[static_cast<std::size_t>(f.vars[k])], jk[k].cols()) = jk[k];
    J = f.sqrt_info * J;
    r = f.sqrt_info * r;
    *H += J.transpose() * J;
    *b += J.transpose() * r;
  }
}
}  // namespace

TEST_CASE("Marginal prior equals the dense marginal to 1e-9", "[factors][marginalization]") {
  const Window w = make_window();
  std::vector<int> kept;
  const auto prior = marginalize(w.vars, w.factors, &kept);
  REQUIRE(prior);
  REQUIRE(kept.size() == w.vars.size() - 3);
  CHECK(kept.front() == 3);
  Eigen::MatrixXd H;
  Eigen::VectorXd b;
  std::vector<int> col;
  dense_system(w, &H, &b, &col);
  const int nm = col[3];
  const int nk = static_cast<int>(H.rows()) - nm;
  // Covariance form: the marginal information is the inverse of the kept block of H^-1.
  const Eigen::MatrixXd Sigma = H.inverse();
  const Eigen::MatrixXd H_marg = Sigma.bottomRightCorner(nk, nk).inverse();
  const Eigen::MatrixXd Hs = prior->information();
  CHECK(prior->residual_dim() == nk);  // full rank here
  CHECK((Hs - H_marg).norm() <= 1e-9 * H_marg.norm());
  // The information vector: b* = b_k - H_km H_mm^-1 b_m, from the dense blocks.
  const Eigen::MatrixXd Hkm = H.bottomLeftCorner(nk, nm);
  const Eigen::VectorXd b_ref = b.tail(nk) - Hkm * H.topLeftCorner(nm, nm).ldlt().solve(b.head(nm));
  CHECK((prior->information_vector() - b_ref).norm() <= 1e-9 * b_ref.norm());
  // And the kept part of the full Gauss-Newton step is the prior's own step (H spans 1e-2..1e12 in
  // eigenvalues here, so the steps agree to ~1e-8 rather than 1e-9).
  const Eigen::VectorXd dx = -H.ldlt().solve(b);
  const Eigen::VectorXd dk = -Hs.ldlt().solve(prior->information_vector());
  const Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(H);
  INFO("eigenvalues of H: " << eig.eigenvalues().minCoeff() << " .. " << eig.eigenvalues().maxCoeff());
  CHECK((dk - dx.tail(nk)).norm() <= 1e-7 * dx.tail(nk).norm());
}

TEST_CASE("Marginal prior in a solver Problem: solved alone, the kept variables move by the prior's own step", "[factors][marginalization][solver]") {
  const Window w = make_window();
  std::vector<int> kept;
  const auto prior = marginalize(w.vars, w.factors, &kept);
  REQUIRE(prior);
  solver::Values values;
  solver::Problem problem;
  std::vector<solver::VarId> ids;
  for (int k : kept) {
    const MarginalizationVariable& v = w.vars[static_cast<std::size_t>(k)];
    ids.push_back(v.kind == VarKind::kSE3 ? values.add_se3(load_se3(v.x0.data())) : values.add_vector(v.x0.data(), static_cast<int>(v.x0.size())));
  }
  problem.add_factor(prior, ids);
  solver::SolverOptions so;
  so.max_iterations = 30;
  solver::Solver s(problem, values, so);
  const solver::SolverSummary sum = s.solve();
  INFO(sum.brief());
  REQUIRE(sum.usable());
  // The prior is linear in the tangent at x0 (r = J (x - x0) + r0): its minimum is x0 + dk, dk =
  // -H*^-1 b*, and the minimum cost what the Gauss-Newton model predicts, r0'r0 / 2 - b*'H*^-1 b* / 2.
  const Eigen::VectorXd dk = -prior->information().ldlt().solve(prior->information_vector());
  double worst = 0.0;
  int off = 0;
  for (std::size_t i = 0; i < kept.size(); ++i) {
    const MarginalizationVariable& v = w.vars[static_cast<std::size_t>(kept[i])];
    const int d = v.tangent_dim();
    Eigen::VectorXd moved(d);
    if (v.kind == VarKind::kSE3)
      moved = values.se3(ids[i]).minus(load_se3(v.x0.data()));
    else
      moved = values.vector(ids[i]) - Eigen::Map<const Eigen::VectorXd>(v.x0.data(), d);
    worst = std::max(worst, (moved - dk.segment(off, d)).norm());
    off += d;
  }
  INFO("largest difference to the prior's step " << worst << " (step norm " << dk.norm() << ")");
  CHECK(worst <= 1e-6 * dk.norm());
  double c0 = 0.0;
  {
    std::vector<const double*> p;
    std::vector<std::vector<double>> x0;
    for (int k : kept) x0.push_back(w.vars[static_cast<std::size_t>(k)].x0);
    for (const auto& x : x0) p.push_back(x.data());
    Eigen::VectorXd r0(prior->residual_dim());
    REQUIRE(prior->evaluate(p.data(), r0.data(), nullptr));
    c0 = 0.5 * r0.squaredNorm();
  }
  const double predicted = c0 - 0.5 * prior->information_vector().dot(-dk);
  CHECK(sum.final_cost == Approx(predicted).epsilon(1e-6).margin(1e-9));
}

TEST_CASE("Marginal prior: exact linear model and Jacobians away from x0", "[factors][marginalization]") {
  const Window w = make_window();
  const auto prior = marginalize(w.vars, w.factors);
  REQUIRE(prior);
  std::vector<std::vector<double>> x;
  for (const auto& v : w.vars)
    if (!v.marginalize) x.push_back(v.x0);
  auto eval = [&](const std::vector<std::vector<double>>& y, Eigen::VectorXd* r, double* const* J) {
    std::vector<const double*> p;
    for (const auto& v : y) p.push_back(v.data());
    r->resize(prior->residual_dim());
    return prior->evaluate(p.data(), r->data(), J);
  };
  Eigen::VectorXd r;
  REQUIRE(eval(x, &r, nullptr));
  CHECK((r - prior->r0()).norm() < 1e-12);  // at x0 the residual is r0
  // Move the kept state and check the Jacobians numerically.
  std::mt19937 g(1);
  std::normal_distribution<double> n(0.0, 1.0);
  auto moved = x;
  Vec6 d0;
  for (int k = 0; k < 6; ++k) d0[k] = 0.05 * n(g);
  store_se3(load_se3(x[0].data()).plus(d0), moved[0].data());
  for (std::size_t i = 1; i < moved.size(); ++i)
    for (double& c : moved[i]) c += 0.01 * n(g);
  std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> J;
  std::vector<double*> jp;
  for (int i = 0; i < prior->num_variables(); ++i) J.emplace_back(prior->residual_dim(), prior->tangent_dim(i));
  for (auto& j : J) jp.push_back(j.data());
  REQUIRE(eval(moved, &r, jp.data()));
  for (int i = 0; i < prior->num_variables(); ++i) {
    Eigen::MatrixXd num(prior->residual_dim(), prior->tangent_dim(i));
    for (int c = 0; c < prior->tangent_dim(i); ++c) {
      Eigen::VectorXd rp, rm;
      for (double sgn : {1.0, -1.0}) {
        auto y = moved;
        if (i == 0) {
          Vec6 d = Vec6::Zero();
          d[c] = sgn * 1e-6;
          store_se3(load_se3(moved[0].data()).plus(d), y[0].data());
        } else {
          y[static_cast<std::size_t>(i)][static_cast<std::size_t>(c)] += sgn * 1e-6;
        }
        REQUIRE(eval(y, sgn > 0 ? &rp : &rm, nullptr));
      }
      num.col(c) = (rp - rm) / 2e-6;
    }
    CAPTURE(i);
    CHECK_MATRIX_CLOSE(Eigen::MatrixXd(J[static_cast<std::size_t>(i)]), num, 1e-6);
  }
}

TEST_CASE("Kept variables without information are left out of the prior", "[factors][marginalization]") {
  Window w = make_window();
  w.vars.push_back(vec_var(Vec3(1, 2, 3), false));  // touched by no factor
  std::vector<int> kept;
  const auto prior = marginalize(w.vars, w.factors, &kept);
  REQUIRE(prior);
  CHECK(static_cast<int>(kept.size()) == prior->num_variables());
  CHECK(kept.size() == w.vars.size() - 4);
  CHECK(std::find(kept.begin(), kept.end(), static_cast<int>(w.vars.size()) - 1) == kept.end());
}
