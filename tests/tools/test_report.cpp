// sulvio report's tables on hand-built runs: means over seeds, the change against the baseline and
// its spread over seeds equal their values computed by hand; missing values and ceilings handled.
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>

#include "report_table.hpp"

using namespace sulvio::tools;

namespace {
Run run(const std::string& seq, const std::string& preset, int seed, const std::string& learner, double f2f_t, double f2f_r, double ate) {
  Run r;
  r.sequence = seq;
  r.preset = preset;
  r.seed = seed;
  r.learner = learner;
  r.m.fill(std::numeric_limits<double>::quiet_NaN());
  r.m[kF2fTrans] = f2f_t;
  r.m[kF2fRot] = f2f_r;
  r.m[kAte] = ate;
  r.m[kFps] = 30.0;
  return r;
}
}  // namespace

TEST_CASE("Report tables: means over seeds, changes against the baseline, spread over seeds", "[tools][report]") {
  std::vector<Run> runs = {
      // A: two seeds for both learners.
      run("A", "medium", 1, "uniform", 2.0, 0.10, 0.010), run("A", "medium", 2, "uniform", 4.0, 0.30, 0.020),
      run("A", "medium", 1, "geometric", 1.0, 0.10, 0.005), run("A", "medium", 2, "geometric", 3.0, 0.15, 0.010),
      // B: one seed; geometric worse.
      run("B", "medium", 1, "uniform", 1.0, 0.20, 0.010), run("B", "medium", 1, "geometric", 1.5, 0.10, 0.020),
      // An oracle better than everything: a ceiling, never bold.
      run("A", "medium", 1, "oracle", 0.1, 0.01, 0.001),
      // Another preset is its own table.
      run("A", "hard", 1, "uniform", 5.0, 0.5, 0.05),
  };
  const std::vector<PresetTables> t = build_tables(runs, "uniform");
  REQUIRE(t.size() == 2);
  const PresetTables& m = t[1].preset == "medium" ? t[1] : t[0];
  REQUIRE(m.preset == "medium");
  CHECK(m.learners == std::vector<std::string>{"uniform", "geometric", "oracle"});
  CHECK(m.sequences == std::vector<std::string>{"A", "B"});
  CHECK(m.cells.at("A").at("uniform").mean[kF2fTrans] == Approx(3.0));
  CHECK(m.cells.at("A").at("geometric").mean[kF2fTrans] == Approx(2.0));
  CHECK(m.cells.at("A").at("uniform").seeds == std::vector<int>{1, 2});
  // Per sequence on the means over seeds: A -33.33%, B +50%; mean +8.33%.
  const Change& g = m.change.at("geometric");
  CHECK(g.per_sequence.at("A")[kF2fTrans] == Approx(-100.0 / 3.0));
  CHECK(g.per_sequence.at("B")[kF2fTrans] == Approx(50.0));
  CHECK(g.mean[kF2fTrans] == Approx((-100.0 / 3.0 + 50.0) / 2.0));
  CHECK(g.sequences[kF2fTrans] == 2);
  // Seed by seed: seed 1 over A and B: (-50% + 50%) / 2 = 0; seed 2 over A only: -25%.
  CHECK(g.seed_min[kF2fTrans] == Approx(-25.0));
  CHECK(g.seed_max[kF2fTrans] == Approx(0.0).margin(1e-12));
  // The oracle has A only: its change is over one sequence.
  CHECK(m.change.at("oracle").sequences[kF2fTrans] == 1);
  CHECK(m.change.at("oracle").mean[kF2fTrans] == Approx(100.0 * (0.1 / 3.0 - 1.0)));
  // Missing metrics stay missing.
  CHECK(std::isnan(m.cells.at("A").at("uniform").mean[kBaMs]));

  const std::string md = report_markdown(t, runs, "/nonexistent", {});
  // Row A: geometric's 2.000 cm is the best contender (the oracle's 0.100 is not bold).
  CHECK(md.find("| A | 3.000 / 0.2000 | **2.000** / **0.1250** | 0.100 / 0.0100 |") != std::string::npos);
  CHECK(md.find("**0.100**") == std::string::npos);
  CHECK(md.find("| geometric | +8.3% [-25.0%..+0.0%]") != std::string::npos);
  CHECK(md.find("## Preset `hard`") != std::string::npos);
}

TEST_CASE("Report tables: a baseline nobody ran falls back to the first learner", "[tools][report]") {
  std::vector<Run> runs = {run("A", "real", 0, "multiview", 2.0, 0.1, 0.01), run("A", "real", 0, "geometric", 1.0, 0.1, 0.01)};
  const auto t = build_tables(runs, "uniform");
  REQUIRE(t.size() == 1);
  CHECK(t[0].baseline == "geometric");
  CHECK(t[0].change.at("multiview").mean[kF2fTrans] == Approx(100.0));
  // One learner: no baseline, no changes.
  const auto one = build_tables({run("A", "real", 0, "uniform", 1.0, 0.1, 0.01)}, "uniform");
  CHECK(one[0].baseline.empty());
  CHECK(one[0].change.empty());
}
