// sulvio report: merges `sulvio run` results (summary.json files, wherever they were computed) into
// report.md, results.csv and results.json, with plots from tools/report/plots.py.
//
// A run is identified by its sequence, its preset and seed (simulated folders, from the summary's
// "simulation" record; "real" and 0 otherwise) and its learner label (name and options). Several
// results of one identity (the same sweep merged twice) count once: the newest summary wins.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "report_table.hpp"
#include "common/json_io.hpp"
#include "common/files.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/io_error.hpp"

namespace sulvio::tools {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;

struct ReportArgs {
  std::vector<std::string> dirs;
  std::string out = "out/report";
  std::string baseline = "uniform";
  std::string plots_script = SULVIO_TOOLS_DIR "/report/plots.py";
  /// Debian's python (where python3-matplotlib is installed), ahead of a python3 on PATH that may be another one.
  std::string python = std::filesystem::exists("/usr/bin/python3") ? "/usr/bin/python3" : "python3";
  bool plots = true;
};

/// The number at a JSON path, NaN if absent or null.
double number_at(const Json& j, std::initializer_list<const char*> path) {
  const Json* p = &j;
  for (const char* k : path) {
    if (!p->is_object() || !p->contains(k)) return std::nan("");
    p = &(*p)[k];
  }
  return p->is_number() ? p->get<double>() : std::nan("");
}

Run read_run(const fs::path& summary_path) {
  std::ifstream in(summary_path);
  if (!in) throw IoError(summary_path, "cannot open");
  Json j;
  try {
    j = Json::parse(in);
  } catch (const nlohmann::json::exception& e) {
    throw IoError(summary_path, std::string("not valid JSON: ") + e.what());
  }
  if (!j.is_object() || !j.contains("sequence") || !j.contains("learner")) throw IoError(summary_path, "not a `sulvio run` summary (no sequence or learner)");
  Run r;
  r.dir = summary_path.parent_path().string();
  r.dataset = j.value("dataset", "");
  r.learner = j.value("learner_label", j.value("learner", ""));
  r.interrupted = j.value("interrupted", false);
  r.preset = "real";
  r.seed = 0;
  std::string seq = j.value("sequence", "");
  if (j.contains("simulation") && j["simulation"].is_object()) {
    r.preset = j["simulation"].value("preset", "sim");
    r.seed = j["simulation"].value("seed", 0);
    // Simulated folders are named SEQUENCE_PRESET_seedN by `sulvio batch` and the benchmarks.
    const std::string suffix = "_" + r.preset + "_seed" + std::to_string(r.seed);
    if (seq.size() > suffix.size() && seq.compare(seq.size() - suffix.size(), suffix.size(), suffix) == 0) seq.resize(seq.size() - suffix.size());
  }
  r.sequence = seq;
  r.m[kF2fTrans] = number_at(j, {"eval", "f2f_trans_rmse_cm"});
  r.m[kF2fRot] = number_at(j, {"eval", "f2f_rot_rmse_deg"});
  r.m[kAte] = number_at(j, {"eval", "ate_se3_rmse_m"});
  r.m[kAteRot] = number_at(j, {"eval", "ate_rot_se3_rmse_deg"});
  r.m[kRpe1Trans] = number_at(j, {"eval", "rpe_1m_trans_rmse_m"});
  r.m[kRpe1Rot] = number_at(j, {"eval", "rpe_1m_rot_rmse_deg"});
  r.m[kFps] = number_at(j, {"frames_per_s"});
  r.m[kTrackP50] = number_at(j, {"timing_ms", "tracking", "median"});
  r.m[kTrackP99] = number_at(j, {"timing_ms", "tracking", "p99"});
  r.m[kBaMs] = number_at(j, {"timing_ms", "ba_per_keyframe", "mean"});
  r.m[kLearnerShare] = 100.0 * number_at(j, {"timing_ms", "share", "learner"});
  r.m[kRestarts] = number_at(j, {"restarts"});
  r.mtime = fs::last_write_time(summary_path);
  return r;
}

/// Every summary found; skipped: what was left out and why (for the report's notes).
std::vector<Run> collect(const std::vector<std::string>& dirs, std::vector<std::string>* skipped) {
  std::map<std::tuple<std::string, std::string, int, std::string>, Run> by_id;
  int files = 0, bad = 0;
  for (const std::string& d : dirs) {
    if (!fs::is_directory(d)) throw IoError(d, "not a directory");
    for (const auto& e : fs::recursive_directory_iterator(d, fs::directory_options::skip_permission_denied)) {
      if (!e.is_regular_file() || e.path().filename() != "summary.json") continue;
      ++files;
      try {
        Run r = read_run(e.path());
        if (r.interrupted) {
          skipped->push_back(e.path().string() + ": the run was interrupted; left out");
          spdlog::warn("{}", skipped->back());
          continue;
        }
        auto key = std::make_tuple(r.sequence, r.preset, r.seed, r.learner);
        auto [it, inserted] = by_id.emplace(key, r);
        if (!inserted) {
          spdlog::warn("{} and {}: the same run (sequence {}, preset {}, seed {}, learner {}); the newer one counts", it->second.dir, r.dir,
                       r.sequence, r.preset, r.seed, r.learner);
          if (r.mtime > it->second.mtime) it->second = r;
        }
      } catch (const std::exception& ex) {
        ++bad;
        skipped->push_back(std::string(ex.what()) + "; left out");
        spdlog::warn("{}", skipped->back());
      }
    }
  }
  spdlog::info("{} summaries found, {} runs, {} unreadable", files, by_id.size(), bad);
  std::vector<Run> runs;
  for (auto& [k, r] : by_id) runs.push_back(std::move(r));
  return runs;
}

std::string csv_text(const std::string& v) {
  std::string q = "\"";
  for (char c : v) q += c == '"' ? std::string("\"\"") : std::string(1, c);
  return q + "\"";
}

std::string csv_number(double v) {
  if (!std::isfinite(v)) return "";
  char b[32];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

std::string results_csv(const std::vector<Run>& runs) {
  std::ostringstream o;
  o << "sequence,preset,seed,learner";
  for (int k = 0; k < kNumMetrics; ++k) o << ',' << metric_key(static_cast<Metric>(k));
  o << ",dir\n";
  for (const Run& r : runs) {
    o << csv_text(r.sequence) << ',' << csv_text(r.preset) << ',' << r.seed << ',' << csv_text(r.learner);
    for (double v : r.m) o << ',' << csv_number(v);
    o << ',' << csv_text(r.dir) << '\n';
  }
  return o.str();
}

Json number_json(double v) { return std::isfinite(v) ? Json(v) : Json(nullptr); }

Json results_json(const std::vector<Run>& runs, const std::vector<PresetTables>& tables) {
  Json j;
  j["format_version"] = 1;
  Json& jr = j["runs"] = Json::array();
  for (const Run& r : runs) {
    Json e;
    e["sequence"] = r.sequence;
    e["preset"] = r.preset;
    e["seed"] = r.seed;
    e["learner"] = r.learner;
    e["dir"] = r.dir;
    e["dataset"] = r.dataset;
    for (int k = 0; k < kNumMetrics; ++k) e[metric_key(static_cast<Metric>(k))] = number_json(r.m[static_cast<std::size_t>(k)]);
    jr.push_back(std::move(e));
  }
  Json& jt = j["presets"] = Json::object();
  for (const PresetTables& t : tables) {
    Json p;
    p["sequences"] = t.sequences;
    p["learners"] = t.learners;
    p["baseline"] = t.baseline;
    Json& cells = p["mean_over_seeds"] = Json::object();
    for (const auto& [seq, per_learner] : t.cells) {
      for (const auto& [learner, c] : per_learner) {
        Json e;
        e["seeds"] = c.seeds;
        for (int k = 0; k < kNumMetrics; ++k) e[metric_key(static_cast<Metric>(k))] = number_json(c.mean[static_cast<std::size_t>(k)]);
        cells[seq][learner] = std::move(e);
      }
    }
    Json& ch = p["change_vs_baseline_percent"] = Json::object();
    for (const auto& [learner, c] : t.change) {
      for (Metric m : {kF2fTrans, kF2fRot, kAte}) {
        Json e;
        e["mean"] = number_json(c.mean[m]);
        e["seed_min"] = number_json(c.seed_min[m]);
        e["seed_max"] = number_json(c.seed_max[m]);
        e["sequences"] = c.sequences[m];
        ch[learner][metric_key(m)] = std::move(e);
      }
    }
    jt[t.preset] = std::move(p);
  }
  return j;
}

int run_report(const ReportArgs& a) {
  std::vector<std::string> skipped;
  const std::vector<Run> runs = collect(a.dirs, &skipped);
  if (runs.empty()) {
    std::string d;
    for (const std::string& x : a.dirs) d += (d.empty() ? "" : ", ") + x;
    throw std::runtime_error("no usable `sulvio run` results (summary.json) under " + d);
  }
  const std::vector<PresetTables> tables = build_tables(runs, a.baseline);
  fs::create_directories(a.out);
  write_atomic(fs::path(a.out) / "results.csv", results_csv(runs));
  const fs::path results = fs::path(a.out) / "results.json";
  write_atomic(results, json_text(results_json(runs, tables)));

  // Plots last: without python3 or matplotlib the tables are still written, and the report says so.
  std::vector<std::string> plot_notes;
  for (const std::string& k : skipped) plot_notes.push_back("Left out: " + k);
  const fs::path plot_dir = fs::path(a.out) / "plots";
  fs::remove_all(plot_dir);  // no image of an earlier report may be taken for one of this one
  if (a.plots) {
    fs::create_directories(plot_dir);
    const std::string cmd = shell_quote(a.python) + " " + shell_quote(a.plots_script) + " --results " + shell_quote(results.string()) + " --out " + shell_quote(plot_dir.string());
    spdlog::info("plots: {}", cmd);
    const int rc = std::system(cmd.c_str());
    if (rc != 0) {
      plot_notes.push_back("The plots failed (`" + cmd + "` exited with " + std::to_string(rc) + "); the tables are complete.");
      spdlog::warn("{}", plot_notes.back());
    }
  }
  const std::string md = report_markdown(tables, runs, fs::path(a.out), plot_notes);
  write_atomic(fs::path(a.out) / "report.md", md);
  std::printf("%s", console_tables(tables).c_str());
  std::printf("\nsulvio report: %zu runs -> %s (report.md, results.csv, results.json%s)\n", runs.size(), a.out.c_str(), a.plots ? ", plots/" : "");
  return 0;
}

}  // namespace

Action register_report(CLI::App& app) {
  auto a = std::make_shared<ReportArgs>();
  app.add_option("dirs", a->dirs, "Folders to search (recursively) for summary.json files of `sulvio run`")->required();
  app.add_option("--out", a->out, "Output folder: report.md, results.csv, results.json, plots/")->capture_default_str();
  app.add_option("--baseline", a->baseline, "Learner label the changes are measured against (the first learner if absent)")->capture_default_str();
  app.add_option("--plots-script", a->plots_script, "The plotting script (python3 with matplotlib)")->capture_default_str();
  app.add_option("--python", a->python, "The python interpreter for the plots")->capture_default_str();
  app.add_flag("!--no-plots", a->plots, "Tables only");
  return [a] { return run_report(*a); };
}

}  // namespace sulvio::tools
