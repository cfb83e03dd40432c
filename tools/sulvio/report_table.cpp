#include "report_table.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <numeric>
#include <set>
#include <sstream>

namespace sulvio::tools {
namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string fmt(double v, int decimals) {
  if (!std::isfinite(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, "%.*f", decimals, v);
  return b;
}

std::string signed_pct(double v) {
  if (!std::isfinite(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, "%+.1f%%", v);
  return b;
}

double mean_of(const std::vector<double>& v) {
  double s = 0.0;
  int n = 0;
  for (double x : v)
    if (std::isfinite(x)) s += x, ++n;
  return n ? s / n : kNaN;
}

/// The mean of a column over every sequence, NaN if one lacks a value (a mean over fewer sequences
/// would not compare with the others).
double mean_all(const std::vector<double>& v) {
  for (double x : v)
    if (!std::isfinite(x)) return kNaN;
  return mean_of(v);
}

/// The lowest finite value of a row among the contenders (ceilings excluded), NaN if none.
double best_of_row(const PresetTables& t, const std::string& seq, Metric m) {
  double best = kNaN;
  for (const std::string& l : t.learners) {
    if (is_ceiling(l)) continue;
    const auto it = t.cells.at(seq).find(l);
    if (it == t.cells.at(seq).end()) continue;
    const double v = it->second.mean[m];
    if (std::isfinite(v) && !(v >= best)) best = v;
  }
  return best;
}

std::string cell_text(const PresetTables& t, const std::string& seq, const std::string& learner, Metric m, int decimals, bool markdown) {
  const auto it = t.cells.at(seq).find(learner);
  if (it == t.cells.at(seq).end()) return "-";
  const double v = it->second.mean[m];
  std::string s = fmt(v, decimals);
  const bool incomplete = std::isfinite(v) && it->second.n[m] < static_cast<int>(it->second.seeds.size());
  // Bold where the value is the row's best as printed (ties in the printed digits are all bold).
  if (markdown && std::isfinite(v) && !is_ceiling(learner) && fmt(best_of_row(t, seq, m), decimals) == s) s = "**" + s + "**";
  // A mean over fewer seeds than the learner ran (some runs have no value) says so.
  if (incomplete) s += " (" + std::to_string(it->second.n[m]) + "/" + std::to_string(it->second.seeds.size()) + ")";
  return s;
}

/// The header of a Markdown table with a column per learner.
void table_header(std::ostringstream& o, const PresetTables& t) {
  o << "| sequence |";
  for (const std::string& l : t.learners) o << ' ' << l << " |";
  o << "\n|---|";
  for (std::size_t i = 0; i < t.learners.size(); ++i) o << "---|";
  o << '\n';
}

/// A Markdown table: rows = sequences (and their mean), columns = learners.
void metric_table(std::ostringstream& o, const PresetTables& t, Metric m, int decimals, const char* caption) {
  o << caption << "\n\n";
  table_header(o, t);
  for (const std::string& s : t.sequences) {
    o << "| " << s << " |";
    for (const std::string& l : t.learners) o << ' ' << cell_text(t, s, l, m, decimals, true) << " |";
    o << '\n';
  }
  o << "| mean |";
  for (const std::string& l : t.learners) {
    std::vector<double> v;
    for (const std::string& s : t.sequences) {
      const auto it = t.cells.at(s).find(l);
      v.push_back(it == t.cells.at(s).end() ? kNaN : it->second.mean[m]);
    }
    o << ' ' << fmt(mean_all(v), decimals) << " |";
  }
  o << "\n\n";
}

std::string seeds_text(const PresetTables& t) {
  std::set<int> seeds;
  for (const auto& [s, per] : t.cells)
    for (const auto& [l, c] : per) seeds.insert(c.seeds.begin(), c.seeds.end());
  std::string out;
  for (int s : seeds) out += (out.empty() ? "" : ", ") + std::to_string(s);
  return out;
}

}  // namespace

const char* metric_key(Metric m) {
  switch (m) {
    case kF2fTrans: return "f2f_trans_cm";
    case kF2fRot: return "f2f_rot_deg";
    case kAte: return "ate_se3_m";
    case kAteRot: return "ate_rot_deg";
    case kRpe1Trans: return "rpe_1m_trans_m";
    case kRpe1Rot: return "rpe_1m_rot_deg";
    case kFps: return "frames_per_s";
    case kTrackP50: return "tracking_p50_ms";
    case kTrackP99: return "tracking_p99_ms";
    case kBaMs: return "ba_ms_per_keyframe";
    case kLearnerShare: return "learner_share_percent";
    case kRestarts: return "restarts";
    case kNumMetrics: break;
  }
  return "?";
}

bool is_ceiling(const std::string& learner) { return learner.rfind("oracle", 0) == 0; }

std::vector<PresetTables> build_tables(const std::vector<Run>& runs, const std::string& baseline) {
  std::map<std::string, std::vector<const Run*>> by_preset;
  for (const Run& r : runs) by_preset[r.preset].push_back(&r);
  std::vector<PresetTables> out;
  for (const auto& [preset, rs] : by_preset) {
    PresetTables t;
    t.preset = preset;
    std::set<std::string> seqs, learners;
    // [sequence][learner][seed] -> run
    std::map<std::string, std::map<std::string, std::map<int, const Run*>>> idx;
    for (const Run* r : rs) {
      seqs.insert(r->sequence);
      learners.insert(r->learner);
      idx[r->sequence][r->learner][r->seed] = r;
    }
    t.sequences.assign(seqs.begin(), seqs.end());
    t.baseline = *learners.begin();
    if (learners.count(baseline)) {
      t.baseline = baseline;
    } else {
      for (const std::string& l : learners)
        if (!is_ceiling(l)) {
          t.baseline = l;
          break;
        }
    }
    t.learners.push_back(t.baseline);
    for (const std::string& l : learners)
      if (l != t.baseline) t.learners.push_back(l);
    if (t.learners.size() == 1) t.baseline.clear();
    for (const std::string& s : t.sequences) {
      for (const auto& [l, per_seed] : idx[s]) {
        Cell c;
        for (int k = 0; k < kNumMetrics; ++k) {
          std::vector<double> v;
          for (const auto& [seed, r] : per_seed) v.push_back(r->m[static_cast<std::size_t>(k)]);
          c.mean[static_cast<std::size_t>(k)] = mean_of(v);
          c.n[static_cast<std::size_t>(k)] = static_cast<int>(std::count_if(v.begin(), v.end(), [](double x) { return std::isfinite(x); }));
        }
        for (const auto& [seed, r] : per_seed) c.seeds.push_back(seed);
        t.cells[s][l] = c;
      }
    }
    if (!t.baseline.empty()) {
      // Paired by seed: a learner's run is compared with the baseline's run of the same sequence and
      // seed. Per sequence, the mean of those per-seed changes; the headline, their mean over
      // sequences; the spread, the same mean over sequences taken seed by seed (lowest..highest).
      for (const std::string& l : t.learners) {
        if (l == t.baseline) continue;
        Change ch;
        for (int k = 0; k < kNumMetrics; ++k) {
          const auto m = static_cast<std::size_t>(k);
          std::vector<double> per_seq;
          std::map<int, std::vector<double>> per_seed;
          for (const std::string& s : t.sequences) {
            std::vector<double> paired;
            for (const auto& [seed, r] : idx[s][l]) {
              const auto it = idx[s][t.baseline].find(seed);
              if (it == idx[s][t.baseline].end()) continue;
              const double bs = it->second->m[m], as = r->m[m];
              if (!std::isfinite(as) || !std::isfinite(bs) || bs == 0.0) continue;
              const double pct = 100.0 * (as / bs - 1.0);
              paired.push_back(pct);
              per_seed[seed].push_back(pct);
            }
            if (paired.empty()) continue;
            ch.per_sequence[s][m] = mean_of(paired);
            per_seq.push_back(mean_of(paired));
          }
          ch.mean[m] = mean_of(per_seq);
          ch.sequences[m] = static_cast<int>(per_seq.size());
          ch.seed_min[m] = ch.seed_max[m] = kNaN;
          for (const auto& [seed, v] : per_seed) {
            const double x = mean_of(v);
            if (!(x >= ch.seed_min[m])) ch.seed_min[m] = x;
            if (!(x <= ch.seed_max[m])) ch.seed_max[m] = x;
          }
        }
        t.change[l] = ch;
      }
    }
    out.push_back(std::move(t));
  }
  return out;
}

std::string report_markdown(const std::vector<PresetTables>& tables, const std::vector<Run>& runs, const std::filesystem::path& out_dir,
                            const std::vector<std::string>& notes) {
  std::ostringstream o;
  o << "# sulvio report\n\n" << runs.size() << " runs. Every value is the mean over the seeds of a sequence; the best value of each row is bold";
  o << " (learners named `oracle...` are ceilings, never bold). Raw values per run: `results.csv`; everything: `results.json`.\n\n";
  for (const std::string& n : notes) o << "> " << n << "\n\n";
  for (const PresetTables& t : tables) {
    o << "## Preset `" << t.preset << "` (seeds " << seeds_text(t) << ")\n\n";
    o << "Frame-to-frame RPE, the paper's Table 1: translation (cm) / rotation (deg).\n\n";
    table_header(o, t);
    for (const std::string& s : t.sequences) {
      o << "| " << s << " |";
      for (const std::string& l : t.learners) o << ' ' << cell_text(t, s, l, kF2fTrans, 3, true) << " / " << cell_text(t, s, l, kF2fRot, 4, true) << " |";
      o << '\n';
    }
    o << "| mean |";
    for (const std::string& l : t.learners) {
      std::vector<double> tr, rot;
      for (const std::string& s : t.sequences) {
        const auto it = t.cells.at(s).find(l);
        tr.push_back(it == t.cells.at(s).end() ? kNaN : it->second.mean[kF2fTrans]);
        rot.push_back(it == t.cells.at(s).end() ? kNaN : it->second.mean[kF2fRot]);
      }
      o << ' ' << fmt(mean_all(tr), 3) << " / " << fmt(mean_all(rot), 4) << " |";
    }
    o << "\n\n";
    metric_table(o, t, kAte, 4, "ATE after SE(3) alignment, rmse (m).");
    metric_table(o, t, kRpe1Trans, 4, "RPE over 1 m, translation rmse (m).");
    metric_table(o, t, kRpe1Rot, 3, "RPE over 1 m, rotation rmse (deg).");
    if (!t.baseline.empty()) {
      o << "Change against `" << t.baseline << "` (negative is better), paired by seed: per sequence the mean of the per-seed changes, the";
      o << " mean of those over sequences, and in brackets the same mean taken seed by seed, lowest..highest.\n\n";
      o << "| learner | f2f translation | f2f rotation | ATE | sequences paired |\n|---|---|---|---|---|\n";
      for (const auto& [l, c] : t.change) {
        o << "| " << l << " |";
        for (Metric m : {kF2fTrans, kF2fRot, kAte})
          o << ' ' << signed_pct(c.mean[m]) << " [" << signed_pct(c.seed_min[m]) << ".." << signed_pct(c.seed_max[m]) << "] |";
        o << ' ' << c.sequences[kF2fTrans] << " |\n";
      }
      o << "\nPer sequence, f2f translation / rotation change against `" << t.baseline << "`:\n\n| sequence |";
      for (const auto& [l, c] : t.change) o << ' ' << l << " |";
      o << "\n|---|";
      for (std::size_t i = 0; i < t.change.size(); ++i) o << "---|";
      o << '\n';
      for (const std::string& s : t.sequences) {
        o << "| " << s << " |";
        for (const auto& [l, c] : t.change) {
          const auto it = c.per_sequence.find(s);
          if (it == c.per_sequence.end()) o << " - |";
          else o << ' ' << signed_pct(it->second[kF2fTrans]) << " / " << signed_pct(it->second[kF2fRot]) << " |";
        }
        o << '\n';
      }
      o << '\n';
    }
    o << "Timing, mean over the runs of each learner: frames/s of the whole run, tracking ms per frame (median, p99), window BA ms per";
    o << " keyframe, the learner's share of all processing.\n\n| learner | frames/s | tracking p50 | tracking p99 | BA ms / keyframe | learner % | restarts |\n";
    o << "|---|---|---|---|---|---|---|\n";
    for (const std::string& l : t.learners) {
      std::array<std::vector<double>, kNumMetrics> v;
      for (const Run& r : runs)
        if (r.preset == t.preset && r.learner == l)
          for (int k = 0; k < kNumMetrics; ++k) v[static_cast<std::size_t>(k)].push_back(r.m[static_cast<std::size_t>(k)]);
      o << "| " << l << " | " << fmt(mean_of(v[kFps]), 1) << " | " << fmt(mean_of(v[kTrackP50]), 2) << " | " << fmt(mean_of(v[kTrackP99]), 2)
        << " | " << fmt(mean_of(v[kBaMs]), 1) << " | " << fmt(mean_of(v[kLearnerShare]), 2) << " | " << fmt(mean_of(v[kRestarts]), 2) << " |\n";
    }
    o << '\n';
    // Plots written by tools/report/plots.py, when they exist.
    const std::filesystem::path pd = out_dir / "plots";
    std::vector<std::string> pngs;
    std::error_code ec;
    if (std::filesystem::is_directory(pd, ec))
      for (const auto& e : std::filesystem::directory_iterator(pd, ec))
        if (e.path().extension() == ".png" && e.path().filename().string().find("_" + t.preset + "_") != std::string::npos)
          pngs.push_back(e.path().filename().string());
    std::sort(pngs.begin(), pngs.end());
    for (const std::string& p : pngs) o << "![" << p << "](plots/" << p << ")\n\n";
  }
  return o.str();
}

std::string console_tables(const std::vector<PresetTables>& tables) {
  std::ostringstream o;
  for (const PresetTables& t : tables) {
    o << "\npreset " << t.preset << ": frame-to-frame RPE, translation cm / rotation deg (mean over seeds)\n";
    char b[256];
    std::snprintf(b, sizeof b, "  %-22s", "sequence");
    o << b;
    for (const std::string& l : t.learners) {
      std::snprintf(b, sizeof b, " %18.18s", l.c_str());
      o << b;
    }
    o << '\n';
    for (const std::string& s : t.sequences) {
      std::snprintf(b, sizeof b, "  %-22s", s.c_str());
      o << b;
      for (const std::string& l : t.learners) {
        const std::string c = cell_text(t, s, l, kF2fTrans, 3, false) + " / " + cell_text(t, s, l, kF2fRot, 4, false);
        std::snprintf(b, sizeof b, " %18s", c.c_str());
        o << b;
      }
      o << '\n';
    }
    for (const auto& [l, c] : t.change) {
      std::snprintf(b, sizeof b, "  %s against %s: f2f translation %s [%s..%s], rotation %s [%s..%s], ATE %s over %d sequences\n", l.c_str(),
                    t.baseline.c_str(), signed_pct(c.mean[kF2fTrans]).c_str(), signed_pct(c.seed_min[kF2fTrans]).c_str(),
                    signed_pct(c.seed_max[kF2fTrans]).c_str(), signed_pct(c.mean[kF2fRot]).c_str(), signed_pct(c.seed_min[kF2fRot]).c_str(),
                    signed_pct(c.seed_max[kF2fRot]).c_str(), signed_pct(c.mean[kAte]).c_str(), c.sequences[kF2fTrans]);
      o << b;
    }
  }
  return o.str();
}

}  // namespace sulvio::tools
