// sulvio batch: every (sequence, learner, seed) as one `sulvio run` process, J at a time, with its
// summary.json as the result. Simulated sequences are rendered once (`sulvio simulate --if-missing`)
// and shared by every learner. Resumable: a run whose summary.json exists (written atomically by
// `sulvio run`) and is not marked interrupted is finished and skipped. --emit-jobs writes the same
// work as one self-contained shell command per line, for GNU parallel or a Slurm job array.
//
// Layout of --out DIR:
//   batch.json            the command line, the git commit, the config, every job and its final status
//                         (done, failed (exit N), interrupted, not started, finished before; appended runs)
//   sim/SEQ_PRESET_seedN  rendered sequences
//   runs/NAME/            one `sulvio run --out` per job; runs/NAME.log its stdout and stderr
#include <spdlog/spdlog.h>
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "common/json_io.hpp"
#include "common/files.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/io_error.hpp"
#include "sulvio/learning/registry.hpp"

namespace sulvio::tools {
namespace {

namespace fs = std::filesystem;
using Json = nlohmann::ordered_json;
using Clock = std::chrono::steady_clock;

std::atomic<bool> g_batch_stop{false};
void on_batch_stop(int) { g_batch_stop = true; }

struct BatchArgs {
  std::vector<std::string> datasets, simulate_from, learners_raw, run_args;
  std::string calib = SULVIO_SOURCE_DIR "/data/euroc/calibration", preset = "medium", config, out, emit_jobs;
  int seeds = 1, first_seed = 1, jobs = 2, debug_every = 0;
  double start = 0.0, seconds = 0.0;
  bool deterministic = false, truth_calibration = false, report = false;
};

struct Learner {
  std::string name;
  std::vector<std::string> options;  ///< KEY=VALUE
  std::string label() const {
    std::string s = name;
    for (std::size_t i = 0; i < options.size(); ++i) s += (i ? "," : ":") + options[i];
    return s;
  }
  /// A file-name-safe tag of the label.
  std::string tag() const {
    std::string s;
    for (char c : label()) s += (std::isalnum(static_cast<unsigned char>(c)) || c == '.' || c == '-') ? c : '_';
    return s;
  }
};

/// "uniform,multiview:lambda=1,min_observations=3" -> uniform; multiview with two options (a token
/// with '=' and no ':' is another option of the learner before it).
std::vector<Learner> parse_learners(const std::vector<std::string>& raw) {
  std::vector<Learner> out;
  for (const std::string& r : raw) {
    std::stringstream ss(r);
    std::string tok;
    while (std::getline(ss, tok, ',')) {
      if (tok.empty()) continue;
      const auto colon = tok.find(':');
      if (colon == std::string::npos && tok.find('=') != std::string::npos) {
        if (out.empty()) throw std::invalid_argument("--learners: option '" + tok + "' before any learner name");
        out.back().options.push_back(tok);
        continue;
      }
      Learner l;
      l.name = tok.substr(0, colon);
      if (colon != std::string::npos && colon + 1 < tok.size()) l.options.push_back(tok.substr(colon + 1));
      out.push_back(l);
    }
  }
  std::set<std::string> known;
  for (const auto& info : learning::registered_learners()) known.insert(info.name);
  for (Learner& l : out) {
    if (!known.count(l.name)) {
      std::string names;
      for (const std::string& k : known) names += (names.empty() ? "" : ", ") + k;
      throw std::invalid_argument("--learners: unknown learner '" + l.name + "' (known: " + names + ")");
    }
    for (const std::string& o : l.options)
      if (o.find('=') == std::string::npos || o.front() == '=') throw std::invalid_argument("--learners: '" + o + "' of " + l.name + " is not KEY=VALUE");
    // The label `sulvio run` writes: options by key (each key once).
    std::sort(l.options.begin(), l.options.end(), [](const std::string& a, const std::string& b) { return a.substr(0, a.find('=')) < b.substr(0, b.find('=')); });
    for (std::size_t i = 1; i < l.options.size(); ++i)
      if (l.options[i].substr(0, l.options[i].find('=')) == l.options[i - 1].substr(0, l.options[i - 1].find('=')))
        throw std::invalid_argument("--learners: option " + l.options[i].substr(0, l.options[i].find('=')) + " of " + l.name + " given twice");
  }
  std::set<std::string> seen;
  for (const Learner& l : out)
    if (!seen.insert(l.label()).second) throw std::invalid_argument("--learners: " + l.label() + " is given twice");
  if (out.empty()) throw std::invalid_argument("--learners: no learner");
  return out;
}

/// Sequence name of a ground-truth file: NAME=PATH, else the file's stem, or the folder's name for
/// generic stems (groundtruth*.txt, ASL's mav0/state_groundtruth_estimate0/data.csv).
std::pair<std::string, std::string> sequence_of(const std::string& spec) {
  const auto eq = spec.find('=');
  if (eq != std::string::npos && eq > 0) return {spec.substr(0, eq), spec.substr(eq + 1)};
  fs::path p(spec);
  std::string stem = p.stem().string();
  if (stem == "data" && p.parent_path().filename() == "state_groundtruth_estimate0") {
    fs::path up = p.parent_path().parent_path();
    if (up.filename() == "mav0") up = up.parent_path();
    return {up.filename().string(), spec};
  }
  if (stem.rfind("groundtruth", 0) == 0 && !p.parent_path().filename().empty()) return {p.parent_path().filename().string(), spec};
  return {stem, spec};
}

std::string shell_line(const std::vector<std::string>& argv) {
  std::string s;
  for (const std::string& a : argv) {
    if (!s.empty()) s += ' ';
    s += shell_quote(a);
  }
  return s;
}

std::string self_exe() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string("sulvio") : p.string();
}

/// What a shell command prints on stdout (empty if it cannot run).
std::string command_output(const std::string& cmd) {
  std::string out;
  if (FILE* f = popen(cmd.c_str(), "r")) {
    char b[256];
    while (std::fgets(b, sizeof b, f)) out += b;
    pclose(f);
  }
  return out;
}

std::string git_commit() {
  std::string out = command_output("git -C " + shell_quote(SULVIO_SOURCE_DIR) + " rev-parse HEAD 2>/dev/null");
  while (!out.empty() && std::isspace(static_cast<unsigned char>(out.back()))) out.pop_back();
  if (out.empty()) return "unknown";
  const std::string dirty = command_output("git -C " + shell_quote(SULVIO_SOURCE_DIR) + " status --porcelain --untracked-files=no 2>/dev/null");
  return dirty.empty() ? out : out + "-dirty";
}

struct Job {
  std::string name;                 ///< runs/NAME
  std::vector<std::string> argv;    ///< the command (argv[0] is the executable)
  fs::path log, result;             ///< result: the file whose presence means done
  std::string sequence, learner;
  int seed = 0;
  bool simulation = false;
  std::size_t depends_on = SIZE_MAX;  ///< index of a simulation job that must have finished
  /// What made the result: the command without the executable, and the config's text. Kept beside
  /// the log (NAME.job); a finished result made by another command is not reused.
  std::string fingerprint;
  fs::path fingerprint_file;
};

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

bool run_finished(const fs::path& summary) {
  std::ifstream in(summary);
  if (!in) return false;
  try {
    const Json j = Json::parse(in);
    return !j.value("interrupted", false);
  } catch (const nlohmann::json::exception&) {
    return false;
  }
}

std::string last_lines(const fs::path& p, int n) {
  std::ifstream in(p);
  std::vector<std::string> lines;
  std::string l;
  while (std::getline(in, l)) lines.push_back(l);
  std::string out;
  for (std::size_t i = lines.size() > static_cast<std::size_t>(n) ? lines.size() - static_cast<std::size_t>(n) : 0; i < lines.size(); ++i)
    out += "    " + lines[i] + "\n";
  return out;
}

std::string duration_text(double s) {
  char b[32];
  if (s >= 3600) std::snprintf(b, sizeof b, "%dh%02dm", static_cast<int>(s / 3600), static_cast<int>(s / 60) % 60);
  else if (s >= 60) std::snprintf(b, sizeof b, "%dm%02ds", static_cast<int>(s / 60), static_cast<int>(s) % 60);
  else std::snprintf(b, sizeof b, "%ds", static_cast<int>(s));
  return b;
}

/// Runs the jobs J at a time, each as its own process with its output in its log; a job starts once
/// the simulation it needs is done (the first ready job first). A job whose simulation failed is not
/// started. On SIGINT or SIGTERM no new job starts and the running ones are told (SIGINT: they end
/// cleanly with what they computed). Returns the number of failed or not started jobs; *status per
/// job: 0 done, 130 interrupted, -1 not started, -2 skipped, else the exit code.
int run_pool(std::vector<Job>& jobs, int parallel, std::vector<int>* status) {
  status->assign(jobs.size(), -1);
  std::map<pid_t, std::size_t> running;
  std::vector<bool> started(jobs.size(), false);
  std::size_t done = 0;
  int failed = 0;
  bool told = false;
  const auto t0 = Clock::now();
  const bool tty = isatty(STDERR_FILENO);
  auto progress = [&] {
    const double el = std::chrono::duration<double>(Clock::now() - t0).count();
    const std::size_t n = jobs.size();
    const int width = 30;
    const int filled = n ? static_cast<int>(width * done / n) : width;
    std::string bar(static_cast<std::size_t>(filled), '#');
    bar.append(static_cast<std::size_t>(width - filled), '.');
    const std::string eta = done ? duration_text(el / static_cast<double>(done) * static_cast<double>(n - done)) : "?";
    std::fprintf(stderr, "%s[%s] %zu/%zu jobs, %zu running, %d failed, %s elapsed, ETA %s%s", tty ? "\r" : "", bar.c_str(), done, n, running.size(), failed,
                 duration_text(el).c_str(), eta.c_str(), tty ? "   " : "\n");
    std::fflush(stderr);
  };
  bool changed = true;
  while (done < jobs.size()) {
    // Start what may start: the first jobs (in order) whose simulation is done.
    for (std::size_t i = 0; !g_batch_stop && static_cast<int>(running.size()) < parallel && i < jobs.size(); ++i) {
      if (started[i]) continue;
      Job& j = jobs[i];
      if (j.depends_on != SIZE_MAX && (!started[j.depends_on] || (*status)[j.depends_on] == -1)) continue;  // still rendering
      started[i] = true;
      if (j.depends_on != SIZE_MAX && (*status)[j.depends_on] != 0) {
        (*status)[i] = -2;
        ++done, ++failed, changed = true;
        std::fprintf(stderr, "%sskipped %s: its simulation did not finish\n", tty ? "\n" : "", j.name.c_str());
        continue;
      }
      fs::create_directories(j.log.parent_path());
      const pid_t pid = fork();
      if (pid < 0) throw std::runtime_error(std::string("fork failed: ") + std::strerror(errno));
      if (pid == 0) {
        const int fd = ::open(j.log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (fd < 0) {
          std::fprintf(stderr, "sulvio batch: cannot write the log %s: %s\n", j.log.c_str(), std::strerror(errno));
          _exit(126);
        }
        dup2(fd, STDOUT_FILENO);
        dup2(fd, STDERR_FILENO);
        std::vector<char*> args;
        for (std::string& x : j.argv) args.push_back(x.data());
        args.push_back(nullptr);
        // This very binary (not whatever the path holds now: a rebuild during a sweep must not mix binaries).
        execv("/proc/self/exe", args.data());
        std::fprintf(stderr, "sulvio batch: cannot start %s: %s\n", args[0], std::strerror(errno));
        _exit(127);
      }
      running[pid] = i;
      changed = true;
    }
    if (g_batch_stop && !told) {
      told = true;
      for (const auto& [pid, i] : running) ::kill(pid, SIGINT);
      std::fprintf(stderr, "\nsulvio batch: stopping; %zu running jobs asked to finish what they computed\n", running.size());
    }
    if (changed) progress();
    changed = false;
    if (running.empty()) break;
    int ws = 0;
    const pid_t pid = waitpid(-1, &ws, 0);
    if (pid < 0) {
      if (errno == EINTR) continue;  // a stop signal: told above
      throw std::runtime_error(std::string("waitpid failed: ") + std::strerror(errno));
    }
    const auto it = running.find(pid);
    if (it == running.end()) continue;
    const std::size_t idx = it->second;
    running.erase(it);
    ++done;
    changed = true;
    const int rc = WIFEXITED(ws) ? WEXITSTATUS(ws) : 128 + (WIFSIGNALED(ws) ? WTERMSIG(ws) : 0);
    const bool ok = rc == 0 && (jobs[idx].simulation ? fs::exists(jobs[idx].result) : run_finished(jobs[idx].result));
    if (ok) {
      (*status)[idx] = 0;
    } else if (g_batch_stop && rc == 130) {
      (*status)[idx] = 130;
      ++failed;
      std::fprintf(stderr, "%sinterrupted %s (its files so far are kept; run the batch again to redo it)\n", tty ? "\n" : "", jobs[idx].name.c_str());
    } else {
      (*status)[idx] = std::max(rc, 1);
      ++failed;
      std::fprintf(stderr, "%sFAILED %s (exit %d); its log %s ends:\n%s", tty ? "\n" : "", jobs[idx].name.c_str(), rc, jobs[idx].log.c_str(),
                   last_lines(jobs[idx].log, 12).c_str());
    }
  }
  progress();
  std::fprintf(stderr, "\n");
  for (int st : *status) failed += st == -1 ? 1 : 0;  // never started (stopped)
  return failed;
}

int run_batch(const BatchArgs& a) {
  if (a.datasets.empty() == a.simulate_from.empty()) throw std::invalid_argument("give either --datasets or --simulate-from");
  const std::vector<Learner> learners = parse_learners(a.learners_raw);
  // Absolute paths: the job lines must run from any folder and host (GNU parallel over ssh starts in
  // $HOME, Slurm where the job was submitted), and summaries then name their data absolutely.
  auto absolute = [](const std::string& p) { return p.empty() ? p : fs::absolute(p).lexically_normal().string(); };
  const fs::path out = absolute(a.out);
  const std::string calib = absolute(a.calib), config = absolute(a.config);
  const std::string config_text = config.empty() ? std::string() : read_text(config);
  if (!config.empty() && !fs::exists(config)) throw IoError(config, "config not found");
  const std::string exe = self_exe();
  std::vector<Job> jobs;

  struct Source {
    std::string sequence;
    fs::path folder;
    int seed = 0;
    std::size_t sim_job = SIZE_MAX;
  };
  std::vector<Source> sources;
  if (!a.datasets.empty()) {
    for (const std::string& d : a.datasets) {
      if (!fs::is_directory(d)) throw IoError(d, "not a folder (an EuRoC dataset, holding mav0/)");
      fs::path p = fs::weakly_canonical(fs::absolute(d));
      if (p.filename() == "mav0") p = p.parent_path();
      sources.push_back({p.filename().string(), p, 0, SIZE_MAX});
    }
  } else {
    for (const std::string& spec : a.simulate_from) {
      const auto [seq, rel_path] = sequence_of(spec);
      if (!fs::exists(rel_path)) throw IoError(rel_path, "ground-truth trajectory not found");
      const std::string path = absolute(rel_path);
      for (int s = a.first_seed; s < a.first_seed + a.seeds; ++s) {
        Job j;
        j.simulation = true;
        j.sequence = seq;
        j.seed = s;
        j.name = seq + "_" + a.preset + "_seed" + std::to_string(s);
        const fs::path folder = out / "sim" / j.name;
        j.result = folder / "mav0";
        j.log = out / "sim" / (j.name + ".log");
        j.argv = {exe, "simulate", "--if-missing", "--trajectory", path, "--calib", calib, "--out", folder.string(), "--preset", a.preset, "--seed",
                  std::to_string(s)};
        if (a.start > 0) j.argv.insert(j.argv.end(), {"--start", std::to_string(a.start)});
        if (a.seconds > 0) j.argv.insert(j.argv.end(), {"--seconds", std::to_string(a.seconds)});
        sources.push_back({seq, folder, s, jobs.size()});
        jobs.push_back(std::move(j));
      }
    }
  }
  for (const Source& src : sources) {
    for (const Learner& l : learners) {
      Job j;
      j.sequence = src.sequence;
      j.seed = src.seed;
      j.learner = l.label();
      j.name = src.folder.filename().string() + "__" + l.tag();
      const fs::path run_dir = out / "runs" / j.name;
      j.result = run_dir / "summary.json";
      j.log = out / "runs" / (j.name + ".log");
      j.depends_on = src.sim_job;
      j.argv = {exe, "run", src.folder.string(), "--learner", l.name, "--out", run_dir.string(), "--no-progress"};
      for (const std::string& o : l.options) j.argv.insert(j.argv.end(), {"--learner-option", o});
      if (!config.empty()) j.argv.insert(j.argv.end(), {"--config", config});
      if (a.deterministic) j.argv.push_back("--deterministic");
      if (a.truth_calibration) j.argv.push_back("--truth-calibration");
      if (a.debug_every > 0) j.argv.insert(j.argv.end(), {"--debug-images", (run_dir / "debug").string(), "--debug-every", std::to_string(a.debug_every)});
      j.argv.insert(j.argv.end(), a.run_args.begin(), a.run_args.end());
      jobs.push_back(std::move(j));
    }
  }

  std::map<std::string, std::size_t> names;
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    Job& j = jobs[i];
    if (const auto [it, fresh] = names.emplace(j.log.string(), i); !fresh)
      throw std::invalid_argument("two jobs would write " + j.log.parent_path().string() + "/" + j.name + ": `" + shell_line(jobs[it->second].argv) +
                                  "` and `" + shell_line(j.argv) + "` (name the sequences apart, e.g. --simulate-from NAME=PATH)");
    j.fingerprint = shell_line(std::vector<std::string>(j.argv.begin() + 1, j.argv.end())) + "\n" + (j.simulation ? std::string() : config_text);
    j.fingerprint_file = j.log.string().substr(0, j.log.string().size() - 4) + ".job";
  }

  if (!a.emit_jobs.empty()) {
    // One self-contained line per run: its simulation (once, whichever job gets there first; the
    // others find it), then the run, skipped if its result is there already.
    std::ofstream f(a.emit_jobs);
    if (!f) throw IoError(a.emit_jobs, "cannot write");
    std::size_t n = 0;
    for (const Job& j : jobs) {
      if (j.simulation) continue;
      std::string line = "mkdir -p " + shell_quote(j.log.parent_path().string()) + " && { [ -f " + shell_quote(j.result.string()) + " ] && ! grep -q '\"interrupted\": true' " +
                         shell_quote(j.result.string()) + " || { ";
      if (j.depends_on != SIZE_MAX) {
        // flock: the learners of one sequence render it once; the first renders, the others wait and
        // find it (and --if-missing renders into a temporary folder renamed at the end, so a killed
        // job leaves nothing half-written).
        const Job& s = jobs[j.depends_on];
        line += "mkdir -p " + shell_quote(s.log.parent_path().string()) + " && flock " + shell_quote(s.log.string() + ".lock") + " " + shell_line(s.argv) + " >> " +
                shell_quote(s.log.string()) + " 2>&1 && ";
      }
      line += shell_line(j.argv) + " > " + shell_quote(j.log.string()) + " 2>&1; }; }";
      f << line << "\n";
      ++n;
    }
    if (!f) throw IoError(a.emit_jobs, "cannot write");
    std::printf("sulvio batch: %zu run commands written to %s (GNU parallel: parallel --jobs N < %s)\n", n, a.emit_jobs.c_str(), a.emit_jobs.c_str());
    return 0;
  }

  fs::create_directories(out);
  // The record of this batch: appended to when resumed (a new entry per invocation).
  Json record;
  const fs::path record_path = out / "batch.json";
  if (std::ifstream in(record_path); in) {
    try {
      record = Json::parse(in);
    } catch (const nlohmann::json::exception& e) {
      throw IoError(record_path, std::string("not valid JSON (a batch record): ") + e.what());
    }
    if (!record.is_object() || (record.contains("invocations") && !record["invocations"].is_array()))
      throw IoError(record_path, "not a batch record (an object with an \"invocations\" array)");
  }
  Json inv;
  inv["command_line"] = command_line();
  inv["git_commit"] = git_commit();
  inv["started_utc"] = [] {
    char b[32];
    const std::time_t t = std::time(nullptr);
    std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
    return std::string(b);
  }();
  if (!config.empty()) {
    std::ifstream c(config);
    if (!c) throw IoError(config, "cannot open the config");
    std::stringstream ss;
    ss << c.rdbuf();
    inv["config_file"] = config;
    inv["config"] = ss.str();
  }
  std::vector<Job> todo;
  std::size_t kept = 0;
  std::map<std::size_t, std::size_t> new_index;  // simulation job index -> index in todo
  for (std::size_t i = 0; i < jobs.size(); ++i) {
    Job j = jobs[i];
    const bool finished = j.simulation ? fs::exists(j.result) : run_finished(j.result);
    if (finished) {
      // Made by another command (other options, config, segment): refused rather than reused.
      // Results without a record (from job lines, or copied in) count as finished.
      if (fs::exists(j.fingerprint_file) && read_text(j.fingerprint_file) != j.fingerprint)
        throw std::invalid_argument(j.result.parent_path().string() + " was made by another command (" + j.fingerprint_file.string() +
                                    "); use another --out, or remove it to redo it");
      ++kept;
      continue;
    }
    if (j.depends_on != SIZE_MAX) {
      const auto it = new_index.find(j.depends_on);
      j.depends_on = it == new_index.end() ? SIZE_MAX : it->second;
    }
    if (j.simulation) new_index[i] = todo.size();
    fs::create_directories(j.fingerprint_file.parent_path());
    std::ofstream(j.fingerprint_file) << j.fingerprint;
    todo.push_back(std::move(j));
  }
  Json& jj = inv["jobs"] = Json::array();
  std::set<std::string> to_do;
  for (const Job& j : todo) to_do.insert(j.name);
  for (const Job& j : jobs) {
    Json e;
    e["name"] = j.name;
    e["kind"] = j.simulation ? "simulate" : "run";
    e["command"] = shell_line(j.argv);
    e["status"] = to_do.count(j.name) ? "pending" : "finished before";  // final statuses are written when the pool ends
    jj.push_back(std::move(e));
  }
  record["invocations"].push_back(inv);
  write_atomic(record_path, json_text(record));
  spdlog::info("sulvio batch: {} jobs ({} sequences x {} learners{}), {} finished already, {} to do, {} at a time; record {}", jobs.size(),
               sources.size(), learners.size(), a.simulate_from.empty() ? "" : " + simulations", kept, todo.size(), a.jobs, record_path.string());

  g_batch_stop = false;
  struct sigaction sa {}, old_int{}, old_term{};
  sa.sa_handler = on_batch_stop;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = 0;  // no SA_RESTART: waitpid returns, and the running jobs are told
  sigaction(SIGINT, &sa, &old_int);
  sigaction(SIGTERM, &sa, &old_term);
  std::vector<int> status;
  const auto t0 = Clock::now();
  const int failed = run_pool(todo, a.jobs, &status);
  sigaction(SIGINT, &old_int, nullptr);
  sigaction(SIGTERM, &old_term, nullptr);
  const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
  int ok = 0;
  for (int s : status) ok += s == 0;
  // The record's final word on each job of this invocation.
  {
    std::map<std::string, int> by_name;
    for (std::size_t k = 0; k < todo.size(); ++k) by_name[todo[k].name] = status[k];
    Json& last = record["invocations"].back();
    for (Json& e : last["jobs"]) {
      const auto it = by_name.find(e["name"].get<std::string>());
      if (it == by_name.end()) continue;
      const int st = it->second;
      e["status"] = st == 0 ? "done" : st == -1 ? "not started (stopped)" : st == -2 ? "skipped (its simulation failed)"
                  : st == 130 ? "interrupted" : "failed (exit " + std::to_string(st) + ")";
    }
    last["wall_s"] = wall;
    last["stopped"] = static_cast<bool>(g_batch_stop);
    write_atomic(record_path, json_text(record));
  }
  std::printf("sulvio batch: %d of %zu jobs done in %s, %d failed%s; results in %s\n", ok, todo.size(), duration_text(wall).c_str(), failed,
              g_batch_stop ? " (interrupted: run it again to resume)" : "", (out / "runs").c_str());
  if (a.report) {
    const std::vector<std::string> rep = {exe, "report", (out / "runs").string(), "--out", (out / "report").string()};
    const int rc = std::system(shell_line(rep).c_str());
    if (rc != 0) spdlog::warn("the report failed ({})", shell_line(rep));
  }
  return failed ? 1 : 0;
}

}  // namespace

Action register_batch(CLI::App& app) {
  auto a = std::make_shared<BatchArgs>();
  app.add_option("--datasets", a->datasets, "EuRoC folders to run (real or simulated)");
  app.add_option("--simulate-from", a->simulate_from,
                 "Ground-truth trajectories to simulate sequences from (TUM .txt or EuRoC .csv; NAME=PATH names the sequence)");
  app.add_option("--calib", a->calib, "With --simulate-from: the calibration folder")->capture_default_str();
  app.add_option("--preset", a->preset, "With --simulate-from: the simulator's preset")->check(CLI::IsMember({"easy", "medium", "hard", "euroc"}))->capture_default_str();
  app.add_option("--seeds", a->seeds, "With --simulate-from: how many seeds")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--first-seed", a->first_seed, "With --simulate-from: the first seed")->capture_default_str();
  app.add_option("--start", a->start, "With --simulate-from: seconds skipped at the start of each trajectory")->check(CLI::NonNegativeNumber);
  app.add_option("--seconds", a->seconds, "With --simulate-from: length of each sequence (0: whole)")->check(CLI::NonNegativeNumber);
  app.add_option("--learners", a->learners_raw, "Learners, comma-separated; NAME or NAME:KEY=VALUE,KEY=VALUE (e.g. uniform,multiview:lambda=1)")->required();
  app.add_option("-j,--jobs", a->jobs, "Runs at a time")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--config", a->config, "Estimator config (YAML) for every run");
  app.add_flag("--deterministic", a->deterministic, "Pass --deterministic to every run");
  app.add_flag("--truth-calibration", a->truth_calibration, "Pass --truth-calibration to every run (simulated folders)");
  app.add_option("--debug-images-every", a->debug_every, "Draw uncertainty ellipses on every N-th frame of each run (0: none)");
  app.add_option("--run-arg", a->run_args, "Extra argument for every `sulvio run` (repeatable)")->allow_extra_args(false);
  app.add_option("--out", a->out, "Batch folder (sim/, runs/, batch.json)")->required();
  app.add_option("--emit-jobs", a->emit_jobs, "Write one self-contained shell command per run to this file instead of running them");
  app.add_flag("--report", a->report, "Run `sulvio report` on the results at the end (into OUT/report)");
  return [a] { return run_batch(*a); };
}

}  // namespace sulvio::tools
