// The learner registry and the uniform learner: options checked by name, a researcher's learner
// registered in one line, the forward pass of uniform.
#include <catch2/catch.hpp>

#include "sulvio/learning/registry.hpp"
#include "sulvio/learning/uniform.hpp"

using namespace sulvio;
using namespace sulvio::learning;

namespace {

/// A learner of the kind docs/learning.md shows: weights by the frontend's KLT residual.
class ResidualWeighted final : public UncertaintyLearner {
 public:
  explicit ResidualWeighted(LearnerOptions& o) : base_(o.number("base_px", 0.5, 1e-3, 100.0)), gain_(o.number("gain_px_per_dn", 0.1, 0.0, 10.0)) {}
  std::string name() const override { return "residual_weighted"; }
  Mat2 information(const ObservationQuery& q) const override {
    const double r = q.observation.quality[QualitySignal::kKltResidual];
    const double s = base_ + gain_ * (std::isfinite(r) ? r : 0.0);
    return Mat2::Identity() / (s * s);
  }
  void update(const Window& w) override { updates += static_cast<int>(w.landmarks.size()); }
  int updates = 0;

 private:
  double base_, gain_;
};

Landmark landmark() {
  Landmark l;
  l.id = 7;
  l.p_w = Vec3(1, 2, 5);
  return l;
}

}  // namespace

TEST_CASE("Uniform learner: one sigma for every observation, options checked by name", "[learning]") {
  std::map<std::string, std::string> eff;
  auto u = make_learner("uniform", {{"sigma_px", "0.5"}}, &eff);
  REQUIRE(u);
  CHECK(u->name() == "uniform");
  CHECK(eff.at("sigma_px") == "0.5");
  const Landmark l = landmark();
  Observation ob;
  const SE3 T;
  const PinholeCamera cam(752, 480, Vec4(458, 457, 367, 248), DistortionModel::kNone, Vec4::Zero());
  const Mat2 info = u->information({l, ob, T, cam});
  CHECK((info - 4.0 * Mat2::Identity()).norm() < 1e-12);
  CHECK_FALSE(u->wants_updates());
  // Defaults are recorded too.
  make_learner("uniform", {}, &eff);
  CHECK(eff.at("sigma_px") == "1");
  // Unknown option, bad value, out of range, unknown learner: each names what is wrong.
  CHECK_THROWS_WITH(make_learner("uniform", {{"sigma", "1"}}), Catch::Contains("unknown option 'sigma'") && Catch::Contains("sigma_px"));
  CHECK_THROWS_WITH(make_learner("uniform", {{"sigma_px", "one"}}), Catch::Contains("'sigma_px'") && Catch::Contains("expected a number"));
  CHECK_THROWS_WITH(make_learner("uniform", {{"sigma_px", "-2"}}), Catch::Contains("outside"));
  CHECK_THROWS_WITH(make_learner("nosuch", {}), Catch::Contains("unknown learner 'nosuch'") && Catch::Contains("uniform"));
}

TEST_CASE("A researcher's learner: one class, one registration line", "[learning]") {
  register_learner<ResidualWeighted>("residual_weighted", "sigma grows with the KLT residual");
  CHECK_THROWS_WITH(register_learner<ResidualWeighted>("residual_weighted", "again"), Catch::Contains("already registered"));
  bool listed = false;
  for (const auto& l : registered_learners()) listed |= l.name == "residual_weighted";
  CHECK(listed);
  auto l = make_learner("residual_weighted", {{"base_px", "0.2"}, {"gain_px_per_dn", "0.05"}});
  const Landmark lm = landmark();
  Observation ob;
  ob.quality[QualitySignal::kKltResidual] = 6.0;
  const SE3 T;
  const PinholeCamera cam(752, 480, Vec4(458, 457, 367, 248), DistortionModel::kNone, Vec4::Zero());
  const Mat2 info = l->information({lm, ob, T, cam});
  CHECK(info(0, 0) == Approx(1.0 / (0.5 * 0.5)));
  Window w;
  w.landmarks = {lm, lm};
  l->update(w);
  CHECK(dynamic_cast<ResidualWeighted&>(*l).updates == 2);
}
