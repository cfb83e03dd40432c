// The tables of `sulvio report`: runs grouped by preset, sequence and learner, means over seeds,
// each learner's change against a baseline with its spread over seeds, and their Markdown.
#pragma once

#include <array>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace sulvio::tools {

enum Metric {
  kF2fTrans,      ///< frame-to-frame RPE, translation rmse (cm): the paper's Table 1
  kF2fRot,        ///< frame-to-frame RPE, rotation rmse (deg)
  kAte,           ///< ATE after SE(3) alignment, rmse (m)
  kAteRot,        ///< rotation after the same alignment, rmse (deg)
  kRpe1Trans,     ///< RPE over 1 m, translation rmse (m)
  kRpe1Rot,       ///< RPE over 1 m, rotation rmse (deg)
  kFps,           ///< frames per second, whole run
  kTrackP50,      ///< tracking ms per frame, median
  kTrackP99,      ///< tracking ms per frame, 99th percentile
  kBaMs,          ///< window BA ms per keyframe, mean
  kLearnerShare,  ///< learner time, % of all processing
  kRestarts,      ///< segments restarted
  kNumMetrics
};
/// Column name in results.csv and results.json.
const char* metric_key(Metric m);

struct Run {
  std::string dir, dataset;
  std::string sequence, preset, learner;
  int seed = 0;
  bool interrupted = false;
  std::array<double, kNumMetrics> m{};  ///< NaN where the summary has no value
  std::filesystem::file_time_type mtime{};
};

struct Cell {
  std::array<double, kNumMetrics> mean{};  ///< over the seeds with a value (NaN if none)
  std::array<int, kNumMetrics> n{};        ///< how many seeds have a value
  std::vector<int> seeds;                  ///< the seeds run
};

struct Change {
  /// Per metric, paired by seed (a learner's run against the baseline's of the same sequence and
  /// seed, (learner / baseline - 1) in %): per sequence the mean over its seeds; mean, the mean of
  /// those over sequences; seed_min..seed_max, the lowest and highest of the mean over sequences
  /// taken seed by seed.
  std::array<double, kNumMetrics> mean{}, seed_min{}, seed_max{};
  std::array<int, kNumMetrics> sequences{};  ///< how many sequences the mean is over
  std::map<std::string, std::array<double, kNumMetrics>> per_sequence;
};

struct PresetTables {
  std::string preset;
  std::vector<std::string> sequences;  ///< sorted
  std::vector<std::string> learners;   ///< the baseline first, then by name
  std::string baseline;                ///< empty if there is only one learner
  std::map<std::string, std::map<std::string, Cell>> cells;  ///< [sequence][learner]
  std::map<std::string, Change> change;                      ///< [learner], baseline excluded
};

/// Groups the runs by preset. baseline: the label to compare against; if no run has it, the first
/// learner by name that is not a ceiling.
std::vector<PresetTables> build_tables(const std::vector<Run>& runs, const std::string& baseline);

/// Learners that are ceilings, not contenders (their label starts with "oracle"): never bold.
bool is_ceiling(const std::string& learner);

/// report.md: Table 1 layout, ATE and RPE tables, changes against the baseline, timing, plots.
std::string report_markdown(const std::vector<PresetTables>& tables, const std::vector<Run>& runs, const std::filesystem::path& out_dir,
                            const std::vector<std::string>& notes);
/// The frame-to-frame table and the changes, as plain text for the terminal.
std::string console_tables(const std::vector<PresetTables>& tables);

}  // namespace sulvio::tools
