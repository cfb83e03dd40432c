// sulvio eval: ATE / frame-to-frame RPE / RPE of an estimate against ground truth.
#include <spdlog/spdlog.h>

#include <cstdio>
#include <fstream>
#include <memory>

#include "common/json_io.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/core/metrics.hpp"
#include "sulvio/core/trajectory_io.hpp"

namespace sulvio::tools {
namespace {

struct EvalArgs {
  std::string gt, est, align = "se3", json;
  double max_diff_s = 0.01;
  std::vector<double> rpe_m = {1.0, 2.0, 5.0, 10.0};
};

using nlohmann::ordered_json;

ordered_json stats_json(const ErrorStats& s, double unit = 1.0) {
  return {{"count", s.count},
          {"rmse", s.rmse * unit},
          {"mean", s.mean * unit},
          {"median", s.median * unit},
          {"std", s.std * unit},
          {"min", s.min * unit},
          {"max", s.max * unit}};
}

void print_row(const char* name, const ErrorStats& s, double unit = 1.0) {
  std::printf("  %-22s %11.6f %11.6f %11.6f %11.6f %11.6f %7zu\n", name, s.rmse * unit, s.mean * unit, s.median * unit,
              s.std * unit, s.max * unit, s.count);
}

int run_eval(const EvalArgs& a) {
  AlignmentMode mode;
  if (!parse_alignment_mode(a.align, &mode)) throw std::invalid_argument("unknown --align '" + a.align + "'");
  const Trajectory gt = read_trajectory(a.gt);
  const Trajectory est = read_trajectory(a.est);
  spdlog::debug("read {} gt poses from {}, {} est poses from {}", gt.size(), a.gt, est.size(), a.est);

  EvalOptions opt;
  opt.align = mode;
  opt.max_diff_ns = static_cast<int64_t>(std::llround(a.max_diff_s * 1e9));
  opt.rpe_distances_m = a.rpe_m;
  const EvalResult r = evaluate(gt, est, opt);
  if (r.pairs < std::min(gt.size(), est.size()) / 2) {
    spdlog::warn("only {} of {} possible poses associated within {} s", r.pairs, std::min(gt.size(), est.size()),
                 a.max_diff_s);
  }

  const Vec3 ypr = r.alignment.R.matrix().eulerAngles(2, 1, 0) * 180.0 / M_PI;
  std::printf("sulvio eval\n  gt   %s (%zu poses)\n  est  %s (%zu poses)\n", a.gt.c_str(), r.gt_poses, a.est.c_str(),
              r.est_poses);
  std::printf("  pairs %zu within %.4f s, gt length %.3f m\n", r.pairs, a.max_diff_s, r.gt_length_m);
  std::printf("  align %s: scale %.6f, t [%.4f %.4f %.4f] m, ypr [%.3f %.3f %.3f] deg\n\n", a.align.c_str(),
              r.alignment.scale, r.alignment.t.x(), r.alignment.t.y(), r.alignment.t.z(), ypr.x(), ypr.y(), ypr.z());
  std::printf("  %-22s %11s %11s %11s %11s %11s %7s\n", "metric", "rmse", "mean", "median", "std", "max", "n");
  print_row("ATE trans [m]", r.ate_m);
  print_row("ATE rot [deg]", r.ate_rot_deg);
  print_row("f2f trans [cm]", r.f2f_trans_m, 100.0);
  print_row("f2f rot [deg]", r.f2f_rot_deg);
  for (const RpeResult& p : r.rpe) {
    char name[64];
    std::snprintf(name, sizeof name, "RPE %g m trans [m]", p.distance_m);
    print_row(name, p.trans_m);
    std::snprintf(name, sizeof name, "RPE %g m rot [deg]", p.distance_m);
    print_row(name, p.rot_deg);
  }
  for (double d : a.rpe_m) {
    bool found = false;
    for (const RpeResult& p : r.rpe) found |= p.distance_m == d;
    if (!found) spdlog::warn("RPE at {} m skipped: the trajectory is only {:.2f} m long", d, r.gt_length_m);
  }

  if (!a.json.empty()) {
    const Vec3& t = r.alignment.t;
    const Eigen::Quaterniond& q = r.alignment.R.quaternion();
    ordered_json j;
    j["gt"] = a.gt;
    j["est"] = a.est;
    j["align"] = a.align;
    j["max_diff_s"] = a.max_diff_s;
    j["pairs"] = r.pairs;
    j["gt_length_m"] = r.gt_length_m;
    j["alignment"] = {{"scale", r.alignment.scale},
                      {"t", ordered_json::array({t.x(), t.y(), t.z()})},
                      {"q_wxyz", ordered_json::array({q.w(), q.x(), q.y(), q.z()})}};
    j["ate_rmse_m"] = r.ate_m.rmse;
    j["ate_mean_m"] = r.ate_m.mean;
    j["ate_median_m"] = r.ate_m.median;
    j["ate_std_m"] = r.ate_m.std;
    j["ate_min_m"] = r.ate_m.min;
    j["ate_max_m"] = r.ate_m.max;
    j["ate_rot_rmse_deg"] = r.ate_rot_deg.rmse;
    j["f2f_trans_rmse_cm"] = r.f2f_trans_m.rmse * 100.0;
    j["f2f_rot_rmse_deg"] = r.f2f_rot_deg.rmse;
    j["f2f_trans_cm"] = stats_json(r.f2f_trans_m, 100.0);
    j["f2f_rot_deg"] = stats_json(r.f2f_rot_deg);
    j["rpe"] = ordered_json::array();
    for (const RpeResult& p : r.rpe) {
      j["rpe"].push_back({{"distance_m", p.distance_m},
                          {"trans_percent", p.trans_percent},
                          {"trans_m", stats_json(p.trans_m)},
                          {"rot_deg", stats_json(p.rot_deg)}});
    }
    write_json_file(a.json, j);
    spdlog::info("wrote {}", a.json);
  }
  return 0;
}

}  // namespace

Action register_eval(CLI::App& app) {
  auto a = std::make_shared<EvalArgs>();
  app.add_option("--gt", a->gt, "Ground truth: TUM (t x y z qx qy qz qw) or EuRoC csv, detected")
      ->required()
      ->check(CLI::ExistingFile);
  app.add_option("--est", a->est, "Estimate, same formats")->required()->check(CLI::ExistingFile);
  app.add_option("--align", a->align, "Alignment of est onto gt")
      ->check(CLI::IsMember({"none", "se3", "sim3", "posyaw"}))
      ->capture_default_str();
  app.add_option("--max-diff", a->max_diff_s, "Max timestamp difference for association [s]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  app.add_option("--rpe", a->rpe_m, "Sub-trajectory lengths for RPE [m]")->capture_default_str();
  app.add_option("--json", a->json, "Write the results as JSON to this file");
  return [a] { return run_eval(*a); };
}

}  // namespace sulvio::tools
