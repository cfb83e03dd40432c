#include "bench/problem_runs.hpp"

#include <ceres/ceres.h>

#include <chrono>
#include <stdexcept>

#include "bench/run_common.hpp"
#include "sulvio/factors/reprojection.hpp"
#include "sulvio/solver/solver.hpp"

namespace sulvio::tools {
namespace {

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

/// Any sulvio factor as a Ceres cost function, whitened by its square-root information. Scratch is
/// per thread and reused: no allocation per evaluation once warm (Ceres' own cost functions allocate
/// none either, so this adapter must not tilt the comparison).
class FactorCost final : public ceres::CostFunction {
 public:
  FactorCost(std::shared_ptr<const Factor> f, std::vector<bool> se3, Eigen::MatrixXd L)
      : f_(std::move(f)), se3_(std::move(se3)), L_(std::move(L)) {
    set_num_residuals(f_->residual_dim());
    for (std::size_t i = 0; i < se3_.size(); ++i) mutable_parameter_block_sizes()->push_back(se3_[i] ? 7 : f_->tangent_dim(static_cast<int>(i)));
    if (L_.size() == 0) L_ = Eigen::MatrixXd::Identity(f_->residual_dim(), f_->residual_dim());
    for (std::size_t i = 0; i < se3_.size(); ++i) total_tangent_ += f_->tangent_dim(static_cast<int>(i));
  }
  bool Evaluate(const double* const* params, double* residuals, double** jacobians) const override {
    const int rd = f_->residual_dim();
    thread_local std::vector<double> scratch;
    thread_local std::vector<double*> jp;
    scratch.resize(static_cast<std::size_t>(rd) * (1 + total_tangent_));
    jp.assign(se3_.size(), nullptr);
    double* r = scratch.data();
    double* J = r + rd;
    if (jacobians) {
      for (std::size_t i = 0; i < se3_.size(); ++i) {
        if (jacobians[i]) jp[i] = J;
        J += rd * f_->tangent_dim(static_cast<int>(i));
      }
    }
    if (!f_->evaluate(params, r, jacobians ? jp.data() : nullptr)) return false;
    Eigen::Map<Eigen::VectorXd>(residuals, rd).noalias() = L_ * Eigen::Map<const Eigen::VectorXd>(r, rd);
    if (jacobians) {
      using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
      for (std::size_t i = 0; i < se3_.size(); ++i) {
        if (!jacobians[i]) continue;
        const int td = f_->tangent_dim(static_cast<int>(i));
        const int amb = se3_[i] ? 7 : td;
        Eigen::Map<RowMat> out(jacobians[i], rd, amb);
        out.leftCols(td).noalias() = L_ * Eigen::Map<const RowMat>(jp[i], rd, td);
        if (amb > td) out.rightCols(amb - td).setZero();
      }
    }
    return true;
  }

 private:
  std::shared_ptr<const Factor> f_;
  std::vector<bool> se3_;
  Eigen::MatrixXd L_;
  int total_tangent_ = 0;
};

/// The reprojection factor, most of every window, as a fixed-size Ceres cost function: the same
/// evaluate() with stack buffers and a 2x2 whitening.
class ReprojectionCost final : public ceres::SizedCostFunction<2, 7, 3> {
 public:
  ReprojectionCost(std::shared_ptr<const Factor> f, const Eigen::MatrixXd& L)
      : f_(std::move(f)), L_(L.size() ? Eigen::Matrix2d(L) : Eigen::Matrix2d::Identity()) {}
  bool Evaluate(const double* const* params, double* residuals, double** jacobians) const override {
    double r[2], J0[12], J1[6];
    double* jp[2] = {jacobians && jacobians[0] ? J0 : nullptr, jacobians && jacobians[1] ? J1 : nullptr};
    if (!f_->evaluate(params, r, jacobians ? jp : nullptr)) return false;
    Eigen::Map<Eigen::Vector2d> res(residuals);
    res = L_ * Eigen::Map<const Eigen::Vector2d>(r);
    if (jacobians && jacobians[0]) {
      Eigen::Map<Eigen::Matrix<double, 2, 7, Eigen::RowMajor>> out(jacobians[0]);
      out.leftCols<6>() = L_ * Eigen::Map<const Eigen::Matrix<double, 2, 6, Eigen::RowMajor>>(J0);
      out.col(6).setZero();
    }
    if (jacobians && jacobians[1]) {
      Eigen::Map<Eigen::Matrix<double, 2, 3, Eigen::RowMajor>> out(jacobians[1]);
      out = L_ * Eigen::Map<const Eigen::Matrix<double, 2, 3, Eigen::RowMajor>>(J1);
    }
    return true;
  }

 private:
  std::shared_ptr<const Factor> f_;
  Eigen::Matrix2d L_;
};

/// A sulvio loss in Ceres: both take rho(s) with its first two derivatives, the same definition.
class LossAdapter final : public ceres::LossFunction {
 public:
  explicit LossAdapter(std::shared_ptr<const solver::Loss> l) : l_(std::move(l)) {}
  void Evaluate(double s, double rho[3]) const override { l_->evaluate(s, rho); }

 private:
  std::shared_ptr<const solver::Loss> l_;
};

}  // namespace

BalRun run_sulvio_problem(const solver::Problem& problem, const solver::Values& values, const BalRunOptions& o) {
  solver::Values copy = values;  // every solver starts from the same values
  solver::Solver s(problem, copy, sulvio_options(o));
  return sulvio_run(s.solve(), o.threads);
}

BalRun run_ceres_problem(const solver::Problem& problem, const solver::Values& values, const BalRunOptions& o,
                         const std::string& linear_solver) {
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<std::vector<double>> vars(static_cast<std::size_t>(values.size()));
  ceres::Problem::Options popt;
  popt.loss_function_ownership = ceres::TAKE_OWNERSHIP;
  ceres::Problem cp(popt);
  auto* ordering = new ceres::ParameterBlockOrdering;
  for (solver::VarId v = 0; v < values.size(); ++v) {
    if (values.is_removed(v)) continue;
    auto& x = vars[static_cast<std::size_t>(v)];
    x.assign(values.data(v), values.data(v) + values.ambient_dim(v));
  }
  // Eliminated as sulvio eliminates: not a variable that shares a factor with another eliminated one.
  std::vector<bool> blocked(vars.size(), false);
  for (const solver::FactorEntry& e : problem.factors()) {
    if (!e.active()) continue;
    int n = 0;
    for (solver::VarId v : e.vars) n += problem.eliminate(v);
    if (n > 1)
      for (solver::VarId v : e.vars) blocked[static_cast<std::size_t>(v)] = blocked[static_cast<std::size_t>(v)] || problem.eliminate(v);
  }
  std::vector<bool> used(vars.size(), false);
  for (const solver::FactorEntry& e : problem.factors()) {
    if (!e.active()) continue;
    std::vector<bool> se3;
    std::vector<double*> blocks;
    for (solver::VarId v : e.vars) {
      se3.push_back(values.kind(v) == VarKind::kSE3);
      blocks.push_back(vars[static_cast<std::size_t>(v)].data());
      if (!used[static_cast<std::size_t>(v)]) {
        used[static_cast<std::size_t>(v)] = true;
        cp.AddParameterBlock(blocks.back(), values.ambient_dim(v));
        if (se3.back()) cp.SetManifold(blocks.back(), new Se3Lift);
        if (values.is_constant(v)) cp.SetParameterBlockConstant(blocks.back());
        const bool elim = problem.eliminate(v) && !blocked[static_cast<std::size_t>(v)] && !values.is_constant(v);
        ordering->AddElementToGroup(blocks.back(), elim ? 0 : 1);
      }
    }
    ceres::CostFunction* cost = nullptr;
    if (dynamic_cast<const ReprojectionFactor*>(e.factor.get()) && se3.size() == 2 && se3[0] && !se3[1]) {
      cost = new ReprojectionCost(e.factor, e.sqrt_info);
    } else {
      cost = new FactorCost(e.factor, se3, e.sqrt_info);
    }
    cp.AddResidualBlock(cost, e.loss ? new LossAdapter(e.loss) : nullptr, blocks);
  }
  const double build_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ceres::Solver::Options opt;
  set_ceres_options(o, ordering, &opt);
  if (linear_solver == "dense_schur") {
    opt.linear_solver_type = ceres::DENSE_SCHUR;
  } else if (linear_solver != "sparse_schur") {
    throw std::invalid_argument("unknown Ceres linear solver " + linear_solver);
  }
  ceres::Solver::Summary s;
  ceres::Solve(opt, &cp, &s);
  BalRun r = ceres_run(s, "ceres_" + linear_solver, o.threads);
  r.phases["build"] = build_s;
  return r;
}

}  // namespace sulvio::tools
