// Continuous-time trajectory: analytic derivatives against finite differences, and a fit to the real
// V1_01 ground truth.
#include "common/numeric.hpp"
#include "sulvio/core/spline.hpp"
#include "sulvio/core/trajectory_io.hpp"

using namespace sulvio;

namespace {
SplineTrajectory v101_spline(Trajectory* gt) {
  *gt = read_trajectory(std::filesystem::path(SULVIO_DATA_DIR) / "euroc" / "V1_01_easy" / "groundtruth_official.txt");
  gt->resize(4000);  // 20 s
  return SplineTrajectory::fit(*gt, 50'000'000);
}
}  // namespace

TEST_CASE("Spline derivatives match finite differences", "[core][spline]") {
  Trajectory gt;
  const SplineTrajectory s = v101_spline(&gt);
  const int64_t h = 10'000;  // 10 us
  for (int64_t t = s.start_ns() + 1'000'000; t < s.end_ns() - 1'000'000; t += 333'333'333) {
    const auto a = s.evaluate(t - h), b = s.evaluate(t + h), c = s.evaluate(t);
    const double dt = 2e-9 * static_cast<double>(h);
    CAPTURE(t);
    CHECK((c.v_w - (b.T_w_b.translation() - a.T_w_b.translation()) / dt).norm() < 1e-6);
    CHECK((c.a_w - (b.v_w - a.v_w) / dt).norm() < 1e-4);
    CHECK((c.omega_b - (a.T_w_b.so3().inverse() * b.T_w_b.so3()).log() / dt).norm() < 1e-6);
  }
}

TEST_CASE("Spline fit follows the real V1_01 ground truth", "[core][spline]") {
  Trajectory gt;
  const SplineTrajectory s = v101_spline(&gt);
  double max_p = 0.0, max_r = 0.0;
  for (const auto& p : gt) {
    if (p.t_ns < s.start_ns() || p.t_ns > s.end_ns()) continue;
    const auto x = s.evaluate(p.t_ns);
    max_p = std::max(max_p, (x.T_w_b.translation() - p.T_w_b.translation()).norm());
    max_r = std::max(max_r, (x.T_w_b.so3().inverse() * p.T_w_b.so3()).log().norm());
  }
  WARN("V1_01, 20 s, knots every 50 ms: max deviation " << max_p * 1e3 << " mm, " << max_r * 180 / M_PI << " deg");
  // Measured 0.12 mm and 0.15 deg: positions are fitted, rotations approximate the knot poses.
  CHECK(max_p < 0.001);
  CHECK(max_r < 0.005);
}
