// The paper's learners and ours against closed forms, Monte-Carlo and degenerate inputs:
// - geometric: the stereo triangulation covariance of a point on cam0's axis has a textbook form
//   (sigma_Z = sqrt(2) Z^2 sigma / (f b)), and its pixel information in cam0 is diag(1, 2) / sigma^2;
// - multiview: the back-projection scatter of hand-placed observations, and its convergence to the
//   propagated per-view noise as views are added (Monte-Carlo);
// - quality: the leverage correction recovers the pixel noise from least-squares residuals, which
//   without it would be 1 - 3/(2n) of the truth;
// - oracle: the bin covariance of known true errors, and `own` weighting;
// - every learner returns a finite, symmetric positive definite Omega for degenerate windows.
#include <catch2/catch.hpp>

#include <Eigen/Cholesky>
#include <random>

#include "sulvio/learning/binned.hpp"
#include "sulvio/learning/geometric.hpp"
#include "sulvio/learning/multiview.hpp"
#include "sulvio/learning/registry.hpp"

using namespace sulvio;
using namespace sulvio::learning;

namespace {

constexpr double kF = 450.0;

std::shared_ptr<const CameraModel> pinhole() {
  return std::make_shared<PinholeCamera>(752, 480, Vec4(kF, kF, 376, 240), DistortionModel::kNone, Vec4::Zero());
}

/// A stereo rig: cam1 b metres to the right of cam0, both looking along the body's z.
Rig rig(double b = 0.11) {
  Rig r;
  r.camera[0] = r.camera[1] = pinhole();
  r.T_b_c[0] = SE3();
  r.T_b_c[1] = SE3(SO3(), Vec3(b, 0, 0));
  return r;
}

/// The observation of p_w by a camera at T_w_c, with a pixel offset.
Observation observe(const Rig& r, int cam, const SE3& T_w_c, const Vec3& p_w, const Vec2& offset_px = Vec2::Zero()) {
  Observation ob;
  ob.camera = cam;
  ob.T_w_c = T_w_c;
  Vec2 uv;
  REQUIRE(r.camera[cam]->project(T_w_c.inverse() * p_w, &uv));
  ob.uv = uv + offset_px;
  Vec3 b;
  REQUIRE(r.camera[cam]->unproject(ob.uv, &b));
  ob.bearing_c = b;
  ob.stereo = true;
  return ob;
}

bool is_spd(const Mat2& m) {
  if (!m.allFinite() || (m - m.transpose()).norm() > 1e-9 * (1.0 + m.norm())) return false;
  return Eigen::LLT<Mat2>(m).info() == Eigen::Success && m.determinant() > 0.0;
}

class FakeTruth final : public ObservationTruth {
 public:
  std::optional<Vec2> true_pixel(const Landmark&, const Observation& ob) const override { return ob.uv - error; }
  std::optional<Vec3> true_point(const Landmark& lm) const override { return lm.p_w; }
  bool is_reference(const Landmark&, const Observation&) const override { return false; }
  Vec2 error = Vec2::Zero();
};

/// Least-squares point from views with fixed poses (Gauss-Newton), the "optimized landmark".
Vec3 refine_point(const Rig& r, const std::vector<Observation>& obs, Vec3 p) {
  for (int it = 0; it < 10; ++it) {
    Mat3 A = Mat3::Zero();
    Vec3 g = Vec3::Zero();
    for (const Observation& ob : obs) {
      const SE3 Tcw = ob.T_w_c.inverse();
      Vec2 uv;
      Eigen::Matrix<double, 2, 3> J;
      REQUIRE(r.camera[ob.camera]->project(Tcw * p, &uv, &J));
      const Eigen::Matrix<double, 2, 3> JR = J * Tcw.rotation_matrix();
      A += JR.transpose() * JR;
      g += JR.transpose() * (ob.uv - uv);
    }
    p += A.ldlt().solve(g);
  }
  return p;
}

}  // namespace

TEST_CASE("Geometric learner: the stereo triangulation covariance and its pixel information in closed form", "[learning]") {
  const Rig r = rig(0.11);
  const double Z = 4.0, sigma = 0.7, b = 0.11;
  Landmark lm;
  lm.id = 1;
  lm.p_w = Vec3(0, 0, Z);  // on cam0's optical axis
  lm.observations = {observe(r, 0, r.T_b_c[0], lm.p_w), observe(r, 1, r.T_b_c[1], lm.p_w)};
  Mat3 S;
  REQUIRE(triangulation_covariance(lm, r, sigma, &S));
  const double s2 = sigma * sigma;
  CHECK(S(0, 0) == Approx(Z * Z / (kF * kF) * s2).epsilon(1e-9));
  CHECK(S(1, 1) == Approx(Z * Z / (kF * kF) * s2 / 2).epsilon(1e-9));
  CHECK(std::sqrt(S(2, 2)) == Approx(std::sqrt(2.0) * Z * Z * sigma / (kF * b)).epsilon(1e-9));
  CHECK(S(0, 2) == Approx(-Z * Z * Z / (kF * kF * b) * s2).epsilon(1e-9));
  auto g = make_learner("geometric", {{"sigma_px", "0.7"}, {"min_sigma_px", "0.01"}});
  const Mat2 omega = g->information({lm, lm.observations[0], r.T_b_c[0], *r.camera[0], &r});
  CHECK(omega(0, 0) == Approx(1.0 / s2).epsilon(1e-9));
  CHECK(omega(1, 1) == Approx(2.0 / s2).epsilon(1e-9));
  CHECK(std::abs(omega(0, 1)) < 1e-9);
  // lambda adds to the information; clipping bounds the implied sigma.
  auto gl = make_learner("geometric", {{"sigma_px", "0.7"}, {"lambda", "1"}, {"min_sigma_px", "0.01"}});
  CHECK(gl->information({lm, lm.observations[0], r.T_b_c[0], *r.camera[0], &r})(0, 0) == Approx(1.0 / s2 + 1.0));
  auto gc = make_learner("geometric", {{"sigma_px", "0.7"}, {"min_sigma_px", "0.6"}});
  CHECK(gc->information({lm, lm.observations[0], r.T_b_c[0], *r.camera[0], &r})(1, 1) == Approx(1.0 / 0.36));
  // Without the rig (a hand-made query) it is the pixel noise itself.
  CHECK(g->information({lm, lm.observations[0], r.T_b_c[0], *r.camera[0]})(1, 1) == Approx(1.0 / s2));
}

TEST_CASE("Multiview learner: the back-projection scatter of hand-placed observations, in closed form", "[learning]") {
  const Rig r = rig();
  const Vec3 p(0, 0, 5);
  // Three cameras with the identity rotation on the x axis; observation k is offset by d_k px.
  const std::vector<double> cx = {-0.2, 0.0, 0.3};
  const std::vector<Vec2> d = {Vec2(0.9, -0.3), Vec2(-0.4, 0.6), Vec2(0.2, 0.1)};
  Window w;
  w.rig = &r;
  Landmark lm;
  lm.id = 9;
  lm.p_w = p;
  for (std::size_t k = 0; k < 3; ++k) {
    lm.observations.push_back(observe(r, 0, SE3(SO3(), Vec3(cx[k], 0, 0)), p, d[k]));
    w.keyframes.push_back({static_cast<int64_t>(k), lm.observations.back().T_w_c});
  }
  w.landmarks = {lm};
  // Identity rotations: X_k - p = depth (offset / f) in x and y, 0 in z (depth 5 for every view).
  Mat3 expected = Mat3::Zero();
  for (const Vec2& dk : d) {
    const Vec3 e(5.0 * dk.x() / kF, 5.0 * dk.y() / kF, 0.0);
    expected += e * e.transpose() / 2.0;
  }
  Mat3 S;
  REQUIRE(multiview_covariance(lm, 3, false, &S));
  CHECK((S - expected).norm() < 1e-12);
  REQUIRE(multiview_covariance(lm, 3, true, &S));
  CHECK(S(0, 1) == 0.0);
  CHECK(S(0, 0) == Approx(expected(0, 0)));
  CHECK_FALSE(multiview_covariance(lm, 4, false, &S));  // fewer than min_observations

  auto mv = make_learner("multiview", {{"min_sigma_px", "0.001"}});
  mv->update(w);
  const Mat3* learned = dynamic_cast<MultiviewLearner&>(*mv).covariance(9);
  REQUIRE(learned);
  CHECK((*learned - expected).norm() < 1e-12);
  // Forward, from the middle camera: C = (f/5)^2 of the x-y block of Sigma (the point is on its axis).
  const Mat2 C = (kF / 5.0) * (kF / 5.0) * expected.topLeftCorner<2, 2>();
  const Mat2 omega = mv->information({lm, lm.observations[1], lm.observations[1].T_w_c, *r.camera[0], &r});
  CHECK((omega - C.inverse()).norm() < 1e-9 * C.inverse().norm());
  // A landmark it has not learned falls back to geometric, or uniform.
  Landmark other = lm;
  other.id = 10;
  Mat3 Sg;
  REQUIRE(triangulation_covariance(other, r, 1.0, &Sg));
  Mat2 Cg;
  REQUIRE(pixel_covariance(*r.camera[0], other.observations[1].T_w_c, other.p_w, Sg, &Cg));
  CHECK((mv->information({other, other.observations[1], other.observations[1].T_w_c, *r.camera[0], &r}) - Cg.inverse()).norm() < 1e-6);
  auto mu = make_learner("multiview", {{"fallback", "uniform"}, {"sigma_px", "2"}});
  CHECK((mu->information({other, other.observations[1], other.observations[1].T_w_c, *r.camera[0], &r}) - 0.25 * Mat2::Identity()).norm() < 1e-12);
}

TEST_CASE("Multiview learner: the covariance converges to the propagated pixel noise as views are added (Monte-Carlo)", "[learning]") {
  const Rig r = rig();
  const double sigma = 0.5;
  const Vec3 p(0.3, -0.2, 6.0);
  std::mt19937 rng(4);
  std::normal_distribution<double> noise(0.0, sigma);
  // Views on an arc around the point, looking at it; the propagated truth in the reference view i:
  // C_i = J_i R_i (1/n sum_k R_k' diag(d_k^2 sigma^2 / f^2, same, 0) R_k) R_i' J_i'.
  auto views = [&](int n) {
    std::vector<SE3> T;
    for (int k = 0; k < n; ++k) {
      const double a = -0.25 + 0.5 * k / std::max(1, n - 1);
      const Vec3 c = p + 6.0 * Vec3(std::sin(a), 0.0, -std::cos(a));
      const Vec3 z = (p - c).normalized(), x = Vec3::UnitY().cross(z).normalized(), y = z.cross(x);
      Mat3 R;
      R << x, y, z;
      T.emplace_back(SO3::from_matrix(R), c);
    }
    return T;
  };
  double previous_error = 1e9;
  for (int n : {4, 12, 48}) {
    const std::vector<SE3> T = views(n);
    const int i = n / 2;
    Mat3 propagated = Mat3::Zero();
    for (const SE3& Tk : T) {
      const double dk = (Tk.inverse() * p).z();
      const Mat3 Rk = Tk.rotation_matrix();
      propagated += Rk * Vec3(1, 1, 0).asDiagonal() * Rk.transpose() * (dk * dk * sigma * sigma / (kF * kF)) / n;
    }
    Mat2 C_true;
    REQUIRE(pixel_covariance(*r.camera[0], T[static_cast<std::size_t>(i)], p, propagated, &C_true));
    Mat2 C_mean = Mat2::Zero();
    const int trials = 300;
    for (int t = 0; t < trials; ++t) {
      Landmark lm;
      lm.id = 1;
      for (const SE3& Tk : T) lm.observations.push_back(observe(r, 0, Tk, p, Vec2(noise(rng), noise(rng))));
      lm.p_w = refine_point(r, lm.observations, p);
      Mat3 S;
      REQUIRE(multiview_covariance(lm, 3, false, &S));
      Mat2 C;
      REQUIRE(pixel_covariance(*r.camera[0], T[static_cast<std::size_t>(i)], lm.p_w, S, &C));
      C_mean += C / trials;
    }
    const double error = (C_mean - C_true).norm() / C_true.norm();
    INFO("views " << n << ": mean C " << C_mean(0, 0) << ", " << C_mean(1, 1) << "; propagated " << C_true(0, 0) << ", " << C_true(1, 1)
                  << "; relative error " << error);
    CHECK(error < previous_error);
    previous_error = error;
  }
  // 48 views: within 5% (the residual's shrinkage, 1 - 3/(2n) against n/(n-1), is below 2% there).
  CHECK(previous_error < 0.05);
}

TEST_CASE("Quality learner: leverage-corrected residuals recover the pixel noise", "[learning]") {
  const Rig r = rig();
  const double sigma = 0.3;
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, sigma);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  auto run = [&](const std::string& forgetting) {
    auto q = make_learner("quality", {{"prior_sigma_px", "1.0"}, {"prior_weight", "1"}, {"forgetting", forgetting}});
    for (int window = 0; window < 30; ++window) {
      Window w;
      w.rig = &r;
      for (int j = 0; j < 200; ++j) {
        Landmark lm;
        lm.id = static_cast<std::uint64_t>(j);
        const Vec3 p(uni(rng), uni(rng), 5.0 + uni(rng));
        for (int k = 0; k < 3; ++k) {  // three keyframes, stereo: n = 6 observations, 3 parameters
          const SE3 T(SO3(), Vec3(0.3 * k, 0, 0));
          for (int c = 0; c < 2; ++c) {
            Observation ob = observe(r, c, T * r.T_b_c[c], p, Vec2(noise(rng), noise(rng)));
            ob.quality[QualitySignal::kKltResidual] = 3.0;  // one bin
            lm.observations.push_back(ob);
          }
        }
        lm.p_w = refine_point(r, lm.observations, p);
        for (Observation& ob : lm.observations) {
          Vec2 uv;
          REQUIRE(r.camera[ob.camera]->project(ob.T_w_c.inverse() * lm.p_w, &uv));
          ob.residual_px = uv - ob.uv;
        }
        w.landmarks.push_back(std::move(lm));
      }
      q->update(w);
    }
    Observation probe;
    probe.quality[QualitySignal::kKltResidual] = 3.0;
    const QualityLearner& ql = dynamic_cast<QualityLearner&>(*q);
    return std::sqrt(0.5 * ql.bins().covariance(QualityBins::bin(probe)).trace());
  };
  const double learned = run("0.9");
  // Uncorrected, a residual's variance is (1 - 3/(2n)) sigma^2 = 0.75 sigma^2 for n = 6: 0.26 px.
  CHECK(learned == Approx(sigma).epsilon(0.04));
  // Another bin, never seen, stays at the prior.
  Observation other;
  other.camera = 1;
  auto q0 = make_learner("quality", {});
  CHECK(q0->information({Landmark{}, other, SE3(), *r.camera[0], &r})(0, 0) == Approx(1.0));
}

TEST_CASE("Quality bins and the oracle: bin covariance of known errors, and own-error weighting", "[learning]") {
  QualityBins bins(1.0, 2.0, 0.5);
  Observation ob;
  ob.quality[QualitySignal::kKltResidual] = 5.0;
  ob.quality[QualitySignal::kPyramidLevel] = 1.0;
  const int b = QualityBins::bin(ob);
  CHECK(b == (0 * QualityBins::kLevels + 1) * QualityBins::kResidualBins + 3);
  // Errors of 0.5 px along x and y, twice each; an outlier (20 px) beyond the gate is left out.
  for (const Vec2& e : {Vec2(0.5, 0), Vec2(-0.5, 0), Vec2(0, 0.5), Vec2(0, -0.5), Vec2(20, 0)}) bins.add(b, e);
  bins.end_window();
  const double k = 2.0 / (2.0 - 9.2103 * std::exp(-9.2103 / 2) / (1.0 - std::exp(-9.2103 / 2)));
  const double expected = (k * 2 * 0.25 + 2.0 * 1.0) / (4.0 + 2.0);
  CHECK(bins.covariance(b)(0, 0) == Approx(expected));
  CHECK(bins.covariance(b)(1, 1) == Approx(expected));
  CHECK(bins.count(b) == 4.0);
  bins.end_window();  // forgetting halves the evidence
  CHECK(bins.count(b) == 2.0);

  CHECK_THROWS_WITH(make_learner("oracle", {}), Catch::Contains("oracle") && Catch::Contains("truth"));
  auto truth = std::make_shared<FakeTruth>();
  LearnerContext ctx;
  ctx.truth = truth;
  truth->error = Vec2(0.3, -0.4);
  auto own = make_learner("oracle", {{"mode", "own"}, {"floor_px", "0.1"}}, nullptr, ctx);
  const Rig r = rig();
  Landmark lm;
  lm.p_w = Vec3(0, 0, 5);
  Observation o = observe(r, 0, SE3(), lm.p_w);
  CHECK(own->information({lm, o, SE3(), *r.camera[0], &r})(0, 0) == Approx(1.0 / (0.5 * 0.25 + 0.01)));
  auto binned = make_learner("oracle", {{"prior_weight", "1e-3"}}, nullptr, ctx);
  Window w;
  w.rig = &r;
  lm.observations.assign(400, o);
  w.landmarks = {lm};
  truth->error = Vec2(0.2, 0.0);
  binned->update(w);
  truth->error = Vec2(-0.2, 0.0);
  binned->update(w);
  const Mat2 omega = binned->information({lm, o, SE3(), *r.camera[0], &r});
  CHECK(1.0 / omega(0, 0) == Approx(k * 0.04).epsilon(1e-3));
}

TEST_CASE("Every learner returns a finite positive definite Omega for degenerate windows", "[learning]") {
  const Rig r = rig();
  auto truth = std::make_shared<FakeTruth>();
  LearnerContext ctx;
  ctx.truth = truth;
  struct Case {
    const char* what;
    Landmark lm;
  };
  std::vector<Case> cases;
  auto make = [&](const char* what, const Vec3& p, const std::vector<SE3>& T, const std::vector<Vec2>& offsets) {
    Landmark lm;
    lm.id = cases.size() + 1;
    lm.p_w = p;
    for (std::size_t k = 0; k < T.size(); ++k) {
      Observation ob;
      ob.camera = 0;
      ob.T_w_c = T[k];
      Vec2 uv;
      if (!r.camera[0]->project(T[k].inverse() * p, &uv)) uv = Vec2(376, 240);
      ob.uv = uv + offsets[k];
      Vec3 bearing;
      if (r.camera[0]->unproject(ob.uv, &bearing)) ob.bearing_c = bearing;
      ob.residual_px = -offsets[k];
      lm.observations.push_back(ob);
    }
    cases.push_back({what, lm});
  };
  const SE3 I;
  make("two views", Vec3(0, 0, 5), {I, SE3(SO3(), Vec3(0.1, 0, 0))}, {Vec2(0.3, 0.1), Vec2(-0.2, 0.4)});
  make("tiny parallax", Vec3(0, 0, 5), {I, SE3(SO3(), Vec3(1e-7, 0, 0))}, {Vec2(0.3, 0), Vec2(0, 0)});
  make("a point at 50 m", Vec3(1, 0, 50), {I, SE3(SO3(), Vec3(0.11, 0, 0)), SE3(SO3(), Vec3(0.3, 0, 0))},
       {Vec2(0.1, 0), Vec2(0, 0.1), Vec2(0.1, 0.1)});
  make("observations that agree exactly", Vec3(0, 0, 5), {I, SE3(SO3(), Vec3(0.2, 0, 0)), SE3(SO3(), Vec3(0.4, 0, 0))},
       {Vec2::Zero(), Vec2::Zero(), Vec2::Zero()});
  make("one view", Vec3(0, 0, 5), {I}, {Vec2(0.2, 0)});
  make("behind every camera", Vec3(0, 0, -5), {I, SE3(SO3(), Vec3(0.2, 0, 0)), SE3(SO3(), Vec3(0.4, 0, 0))},
       {Vec2::Zero(), Vec2::Zero(), Vec2::Zero()});
  make("a huge residual", Vec3(0, 0, 5), {I, SE3(SO3(), Vec3(0.2, 0, 0)), SE3(SO3(), Vec3(0.4, 0, 0))},
       {Vec2(1e6, 0), Vec2(0, -1e6), Vec2::Zero()});
  cases[2].lm.observations[1].camera = 1;  // the rig's other camera (the same model) for one view
  Window w;
  w.rig = &r;
  for (const Case& c : cases) w.landmarks.push_back(c.lm);
  for (const auto& info : registered_learners()) {
    if (info.name == "residual_weighted") continue;  // the other test file's
    for (const std::string& mode : info.name == "oracle" ? std::vector<std::string>{"bins", "own"} : std::vector<std::string>{""}) {
      std::map<std::string, std::string> opts;
      if (!mode.empty()) opts["mode"] = mode;
      auto l = make_learner(info.name, opts, nullptr, ctx);
      for (int round = 0; round < 2; ++round) {  // before and after a backward pass
        for (const Case& c : cases) {
          for (const Observation& ob : c.lm.observations) {
            // oracle `own`: an exact observation (the floor alone) and a true error.
            truth->error = (&ob - c.lm.observations.data()) % 2 == 0 ? Vec2(0.0, 0.0) : Vec2(0.3, -0.2);
            const Mat2 omega = l->information({c.lm, ob, ob.T_w_c, *r.camera[0], &r});
            INFO(info.name << " " << mode << ", " << c.what << ", round " << round << ": " << omega);
            CHECK(is_spd(omega));
          }
        }
        // The whole landmark at once (the window's re-weighting) gives what each observation gets.
        truth->error = Vec2(0.3, -0.2);
        for (const Case& c : cases) {
          std::vector<Mat2> batch;
          l->landmark_information(c.lm, r, &batch);
          REQUIRE(batch.size() == c.lm.observations.size());
          for (std::size_t k = 0; k < batch.size(); ++k) {
            const Observation& ob = c.lm.observations[k];
            const Mat2 one = l->information({c.lm, ob, ob.T_w_c, *r.camera[ob.camera], &r});
            INFO(info.name << " " << mode << ", " << c.what << ", observation " << k << ", round " << round << ": " << batch[k] << " vs " << one);
            CHECK((batch[k] - one).cwiseAbs().maxCoeff() <= 1e-12 * one.cwiseAbs().maxCoeff());
          }
        }
        if (l->wants_updates()) l->update(w);
      }
    }
  }
}
