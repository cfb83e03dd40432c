// Recorded windows: the VIO's own window problems, saved as they go to the solver, read back as the
// same problems (every factor's residual and Jacobians, the values bit for bit, the same solve), and
// damaged files refused with their line.
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "sim/simulation.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/trajectory_io.hpp"
#include "sulvio/estimator/vio.hpp"
#include "sulvio/estimator/window_record.hpp"
#include "sulvio/frontend/image_stream.hpp"
#include "sulvio/solver/solver.hpp"

using namespace sulvio;
using namespace sulvio::estimator;
namespace fs = std::filesystem;

namespace {

/// Residual and Jacobians of every active factor, in id order, at the values.
struct Evaluation {
  std::vector<std::string> types;
  std::vector<Eigen::VectorXd> r;
  std::vector<std::vector<Eigen::MatrixXd>> J;
};

Evaluation evaluate_all(const solver::Problem& p, const solver::Values& v) {
  Evaluation out;
  for (const solver::FactorEntry& e : p.factors()) {
    if (!e.active()) continue;
    const int rd = e.factor->residual_dim();
    std::vector<const double*> params;
    std::vector<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> jac;
    std::vector<double*> jp;
    for (solver::VarId x : e.vars) params.push_back(v.data(x)), jac.emplace_back(rd, v.tangent_dim(x));
    for (auto& j : jac) jp.push_back(j.data());
    Eigen::VectorXd r(rd);
    REQUIRE(e.factor->evaluate(params.data(), r.data(), jp.data()));
    const Eigen::MatrixXd L = e.sqrt_info.size() ? e.sqrt_info : Eigen::MatrixXd::Identity(rd, rd);
    out.types.push_back(typeid(*e.factor).name());
    out.r.push_back(L * r);
    out.J.emplace_back();
    for (auto& j : jac) out.J.back().push_back(L * j);
  }
  return out;
}

double relative(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) { return (a - b).norm() / std::max(1.0, b.norm()); }

struct Recorded {
  std::string text;
  Evaluation eval;
  std::vector<double> raw;  ///< live variables' values, in id order
  double cost = 0.0;        ///< final cost of a solve of the original problem (10 iterations)
};

}  // namespace

TEST_CASE("Recorded windows read back as the same problems, damaged files are refused with their line", "[estimator][record][sim]") {
  const fs::path data = SULVIO_DATA_DIR;
  const fs::path folder = fs::path(SULVIO_TEST_TMP) / "window_record_MH_04_9s";
  {
    std::vector<std::size_t> lines;
    const fs::path gt = data / "euroc" / "MH_04_difficult" / "groundtruth_19s-41s.txt";
    sim::SimulationOptions o;
    o.start_s = 1.0;
    o.seconds = 9.0;
    o.seed = 4;
    o.preset = sim::preset("medium");
    sim::Simulation::create(read_trajectory(gt, &lines), gt, lines, data / "euroc" / "calibration", o).write(folder, /*overwrite=*/true);
  }
  const EurocDataset ds = EurocDataset::open(folder);
  EstimatorOptions o;
  o.deterministic = true;
  o.learner.name = "multiview";  // per-observation anisotropic weights
  VioSystem vio(o, ds.cam0(), ds.cam1(), ds.imu_calibration());
  std::vector<Recorded> recs;
  std::map<std::string, int> kinds;  // factor types seen in the recorded windows
  vio.set_window_recorder([&](const WindowRecordInfo& info, const solver::Problem& p, const solver::Values& v) {
    // Every window is written (the writer must handle all of them); a few are kept for the checks:
    // one before the first marginalization (gauge priors) and full ones (marginal prior).
    const std::string text = window_record_text(info, p, v);
    REQUIRE(text.rfind("sulvio-window 1\n", 0) == 0);
    const bool keep = recs.empty() || (info.keyframes > o.mapping.window_keyframes && recs.size() < 4 && info.keyframe_seq % 5 == 0);
    if (!keep) return;
    Recorded r;
    r.text = text;
    r.eval = evaluate_all(p, v);
    for (solver::VarId x = 0; x < v.size(); ++x)
      if (!v.is_removed(x)) r.raw.insert(r.raw.end(), v.data(x), v.data(x) + v.ambient_dim(x));
    for (const std::string& t : r.eval.types) ++kinds[t];
    solver::Values copy = v;
    solver::SolverOptions so;
    so.max_iterations = 10;
    so.function_tolerance = so.gradient_tolerance = so.parameter_tolerance = 0.0;
    r.cost = solver::Solver(p, copy, so).solve().final_cost;
    recs.push_back(std::move(r));
  });
  StereoImageStream stream(ds);
  StereoImages im;
  std::size_t next_imu = 0;
  while (stream.next(&im)) {
    while (next_imu < ds.imu().size() && ds.imu()[next_imu].t_ns <= im.t_ns + 10'000'000) vio.add_imu(ds.imu()[next_imu++]);
    vio.process(im.t_ns, im.cam0, im.cam1);
  }
  vio.finish();
  REQUIRE(recs.size() >= 3);
  // Every kind of factor the window uses was recorded: reprojection, IMU, bias walk, the gauge priors
  // (SE3 and vectors of 3 and 6), the marginal prior.
  INFO("factor kinds: " << kinds.size());
  CHECK(kinds.size() >= 7);

  for (const Recorded& rec : recs) {
    const RecordedWindow w = parse_window_record(rec.text, "window.txt");
    CHECK(w.values.raw() == rec.raw);  // the start, bit for bit
    const Evaluation e = evaluate_all(w.problem, w.values);
    REQUIRE(e.r.size() == rec.eval.r.size());
    double worst = 0.0;
    for (std::size_t i = 0; i < e.r.size(); ++i) {
      REQUIRE(e.types[i] == rec.eval.types[i]);
      worst = std::max(worst, relative(e.r[i], rec.eval.r[i]));
      for (std::size_t k = 0; k < e.J[i].size(); ++k) worst = std::max(worst, relative(e.J[i][k], rec.eval.J[i][k]));
    }
    INFO(w.problem.num_active() << " factors, " << w.landmarks << " landmarks, " << w.observations << " observations");
    CHECK(worst < 1e-12);
    CHECK(w.observations > 100);
    solver::Values copy = w.values;
    solver::SolverOptions so;
    so.max_iterations = 10;
    so.function_tolerance = so.gradient_tolerance = so.parameter_tolerance = 0.0;
    const double cost = solver::Solver(w.problem, copy, so).solve().final_cost;
    CHECK(std::abs(cost - rec.cost) <= 1e-9 * rec.cost);
  }

  // Written again from what was read, through a file (`sulvio run` writes it atomically, checked by
  // cli.run.record_windows).
  const fs::path file = fs::path(SULVIO_TEST_TMP) / "window_record_test.txt";
  const RecordedWindow back = parse_window_record(recs.back().text, "w");
  std::ofstream(file) << window_record_text({}, back.problem, back.values);
  CHECK(read_window_record(file).observations == back.observations);

  // Damage: each must be an IoError naming the line.
  const std::string good = recs.back().text;
  auto error_of = [](const std::string& text) -> std::string {
    try {
      parse_window_record(text, "w.txt");
    } catch (const IoError& e) {
      return e.what();
    }
    return "(accepted)";
  };
  auto line_of = [&](const std::string& prefix) {  // 1-based line of the first line starting with prefix
    std::size_t pos = good.find("\n" + prefix), line = 2;
    for (std::size_t i = 0; i < pos; ++i) line += good[i] == '\n';
    return line;
  };
  // Truncated: the last line (the factor count) missing, or the file cut in the middle of a factor.
  CHECK_THAT(error_of(good.substr(0, good.rfind("end factors"))), Catch::Contains("truncated"));
  CHECK_THAT(error_of(good.substr(0, good.size() / 2)), Catch::Contains("w.txt:"));
  // A number that is not one, on the first reprojection.
  {
    std::string bad = good;
    const std::size_t at = bad.find(" uv ", bad.find("\nfactor reprojection"));
    bad.replace(at + 4, 1, "x");
    CHECK_THAT(error_of(bad), Catch::Contains("w.txt:" + std::to_string(line_of("factor reprojection")) + ": not a number"));
  }
  // A factor on variables of the wrong kind: the first IMU factor's velocity and biases swapped.
  {
    const std::size_t ln = line_of("factor imu");
    std::string bad = good;
    const std::size_t at = bad.find("\nfactor imu");
    const std::size_t vars = bad.find(" vars 5 ", at) + 8;
    std::istringstream ids(bad.substr(vars, 64));
    std::string pose, vel, bias;
    ids >> pose >> vel >> bias;
    const std::size_t from = vars + pose.size() + 1;
    bad.replace(from, vel.size() + 1 + bias.size(), bias + " " + vel);
    INFO(bad.substr(at + 1, 60));
    CHECK_THAT(error_of(bad), Catch::Contains("w.txt:" + std::to_string(ln) + ": imu factor: variable " + bias + " (argument 2)"));
  }
  // Another version, a zero quaternion, an unknown record.
  CHECK_THAT(error_of("sulvio-window 2\nend factors 0\n"), Catch::Contains("w.txt:1: format version 2"));
  CHECK_THAT(error_of("sulvio-window 1\nvar 0 se3 0 0 0 0 0 0 1 2 3\nend factors 0\n"), Catch::Contains("w.txt:2: SE3 variable: quaternion of norm 0"));
  CHECK_THAT(error_of("sulvio-window 1\nlandmark 0 1 2 3\n"), Catch::Contains("w.txt:2: unknown record 'landmark'"));
  CHECK_THAT(error_of("sulvio-window 1\nvar 0 vector 1 0 17 1 2 3 4 5 6 7 8 9 10 11 12 13 14 15 16 17\nend factors 0\n"),
             Catch::Contains("w.txt:2: an eliminated variable has at most 16 entries"));
  CHECK_THAT(error_of("sulvio-window 1\nloss 0 cauchy 1e-200\n"), Catch::Contains("w.txt:2: loss scale"));
  CHECK_THAT(error_of(""), Catch::Contains("empty"));
  CHECK_THROWS_AS(read_window_record(fs::path(SULVIO_TEST_TMP) / "no_such_window.txt"), IoError);
}
