#include "sulvio/core/metrics.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace sulvio {

namespace {
constexpr double kRadToDeg = 180.0 / M_PI;
}

ErrorStats compute_stats(std::vector<double> v) {
  ErrorStats s;
  s.count = v.size();
  if (v.empty()) return s;
  double sum = 0.0, sq = 0.0;
  for (double x : v) sum += x, sq += x * x;
  const double n = static_cast<double>(v.size());
  s.mean = sum / n;
  s.rmse = std::sqrt(sq / n);
  double var = 0.0;
  for (double x : v) var += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(var / n);  // population std, as numpy's default
  std::sort(v.begin(), v.end());
  s.min = v.front();
  s.max = v.back();
  const std::size_t m = v.size() / 2;
  s.median = v.size() % 2 ? v[m] : 0.5 * (v[m - 1] + v[m]);
  return s;
}

Association associate(const Trajectory& gt, const Trajectory& est, int64_t max_diff_ns) {
  const bool est_longer = est.size() > gt.size();
  const Trajectory& shorter = est_longer ? gt : est;
  const Trajectory& longer = est_longer ? est : gt;
  Association out;
  for (std::size_t i = 0; i < shorter.size(); ++i) {
    const int64_t t = shorter[i].t_ns;
    const auto it = std::lower_bound(longer.begin(), longer.end(), t,
                                     [](const StampedPose& p, int64_t x) { return p.t_ns < x; });
    // Candidates: the first stamp >= t and the one before it; ties go to the earlier one.
    std::size_t best = longer.size();
    int64_t best_diff = 0;
    if (it != longer.begin()) {
      best = static_cast<std::size_t>(it - longer.begin()) - 1;
      best_diff = t - longer[best].t_ns;
    }
    if (it != longer.end() && (best == longer.size() || it->t_ns - t < best_diff)) {
      best = static_cast<std::size_t>(it - longer.begin());
      best_diff = it->t_ns - t;
    }
    if (best < longer.size() && best_diff <= max_diff_ns) {
      out.emplace_back(est_longer ? i : best, est_longer ? best : i);
    }
  }
  return out;
}

double rotation_angle(const SO3& a, const SO3& b) { return (a.inverse() * b).log().norm(); }

EvalResult evaluate(const Trajectory& gt, const Trajectory& est, const EvalOptions& options) {
  EvalResult r;
  r.gt_poses = gt.size();
  r.est_poses = est.size();
  const Association assoc = associate(gt, est, options.max_diff_ns);
  r.pairs = assoc.size();
  if (assoc.size() < 2) {
    throw std::invalid_argument("only " + std::to_string(assoc.size()) +
                                " poses associate within max_diff; check the time bases of the two files");
  }
  std::vector<SE3> G, E;
  std::vector<Vec3> pg, pe;
  for (const auto& [ig, ie] : assoc) {
    G.push_back(gt[ig].T_w_b);
    E.push_back(est[ie].T_w_b);
    pg.push_back(G.back().translation());
    pe.push_back(E.back().translation());
  }
  r.alignment = align_trajectories(options.align, pe, pg);
  for (SE3& T : E) T = r.alignment.apply(T);

  const std::size_t n = G.size();
  std::vector<double> ate_t, ate_r, f2f_t, f2f_r;
  for (std::size_t k = 0; k < n; ++k) {
    ate_t.push_back((G[k].translation() - E[k].translation()).norm());
    ate_r.push_back(rotation_angle(G[k].so3(), E[k].so3()) * kRadToDeg);
  }
  for (std::size_t k = 0; k + 1 < n; ++k) {
    const SE3 rel_g = G[k].inverse() * G[k + 1];
    const SE3 rel_e = E[k].inverse() * E[k + 1];
    f2f_t.push_back((rel_e.translation() - rel_g.translation()).norm());
    f2f_r.push_back(rotation_angle(rel_e.so3(), rel_g.so3()) * kRadToDeg);
  }
  r.ate_m = compute_stats(ate_t);
  r.ate_rot_deg = compute_stats(ate_r);
  r.f2f_trans_m = compute_stats(f2f_t);
  r.f2f_rot_deg = compute_stats(f2f_r);

  // Travelled distance along the associated ground truth.
  std::vector<double> s(n, 0.0);
  for (std::size_t k = 1; k < n; ++k) s[k] = s[k - 1] + (G[k].translation() - G[k - 1].translation()).norm();
  r.gt_length_m = s.back();
  for (double d : options.rpe_distances_m) {
    std::vector<double> et, er, pct;
    std::size_t j = 0;
    for (std::size_t i = 0; i < n; ++i) {
      j = std::max(j, i + 1);
      while (j < n && s[j] - s[i] < d) ++j;
      if (j >= n) break;  // s is non-decreasing: no later start reaches d either
      const SE3 err = (G[i].inverse() * G[j]).inverse() * (E[i].inverse() * E[j]);
      et.push_back(err.translation().norm());
      er.push_back(err.so3().log().norm() * kRadToDeg);
      pct.push_back(100.0 * et.back() / (s[j] - s[i]));
    }
    if (et.empty()) continue;
    RpeResult rp;
    rp.distance_m = d;
    rp.trans_m = compute_stats(et);
    rp.rot_deg = compute_stats(er);
    rp.trans_percent = compute_stats(pct).mean;
    r.rpe.push_back(rp);
  }
  return r;
}

}  // namespace sulvio
