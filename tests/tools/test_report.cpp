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

TEST_CASE("Report tables: means over seeds, changes against the baseline paired by seed, spread over seeds", "[tools][report]") {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<Run> runs = {
      // A: geometric -50% (seed 1), -20% (seed 2).
      run("A", "medium", 1, "uniform", 2.0, 0.10, 0.010), run("A", "medium", 2, "uniform", 4.0, 0.30, 0.020),
      run("A", "medium", 1, "geometric", 1.0, 0.10, 0.005), run("A", "medium", 2, "geometric", 3.2, 0.15, 0.010),
      // B: geometric +50% (seed 1), +30% (seed 2).
      run("B", "medium", 1, "uniform", 1.0, 0.20, 0.010), run("B", "medium", 1, "geometric", 1.5, 0.10, 0.020),
      run("B", "medium", 2, "uniform", 2.0, 0.20, 0.010), run("B", "medium", 2, "geometric", 2.6, 0.10, 0.020),
      // C: geometric's seed 2 has no evaluation (NaN): its cell is over one seed and says so, and
      // only seed 1 is paired.
      run("C", "medium", 1, "uniform", 1.0, 0.10, 0.010), run("C", "medium", 2, "uniform", 1.0, 0.10, 0.010),
      run("C", "medium", 1, "geometric", 1.1, 0.10, 0.010), run("C", "medium", 2, "geometric", nan, nan, nan),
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
  CHECK(m.sequences == std::vector<std::string>{"A", "B", "C"});
  CHECK(m.cells.at("A").at("uniform").mean[kF2fTrans] == Approx(3.0));
  CHECK(m.cells.at("A").at("geometric").mean[kF2fTrans] == Approx(2.1));
  CHECK(m.cells.at("A").at("uniform").seeds == std::vector<int>{1, 2});
  CHECK(m.cells.at("C").at("geometric").mean[kF2fTrans] == Approx(1.1));
  CHECK(m.cells.at("C").at("geometric").n[kF2fTrans] == 1);
  // Per sequence, the mean of the paired per-seed changes: A -35%, B +40%, C +10% (seed 1 only).
  const Change& g = m.change.at("geometric");
  CHECK(g.per_sequence.at("A")[kF2fTrans] == Approx(-35.0));
  CHECK(g.per_sequence.at("B")[kF2fTrans] == Approx(40.0));
  CHECK(g.per_sequence.at("C")[kF2fTrans] == Approx(10.0));
  CHECK(g.mean[kF2fTrans] == Approx(5.0));
  CHECK(g.sequences[kF2fTrans] == 3);
  // Seed by seed over the sequences: seed 1 (-50 + 50 + 10) / 3 = 3.33%, seed 2 (-20 + 30) / 2 = 5%.
  CHECK(g.seed_min[kF2fTrans] == Approx(10.0 / 3.0));
  CHECK(g.seed_max[kF2fTrans] == Approx(5.0));
  // The oracle has A seed 1 only: 0.1 / 2 - 1.
  CHECK(m.change.at("oracle").sequences[kF2fTrans] == 1);
  CHECK(m.change.at("oracle").mean[kF2fTrans] == Approx(-95.0));
  // Missing metrics stay missing.
  CHECK(std::isnan(m.cells.at("A").at("uniform").mean[kBaMs]));

  const std::string md = report_markdown(t, runs, "/nonexistent", {});
  // Row A: geometric's 2.100 cm is the best contender (the oracle's 0.100 is not bold).
  CHECK(md.find("| A | 3.000 / 0.2000 | **2.100** / **0.1250** | 0.100 / 0.0100 |") != std::string::npos);
  CHECK(md.find("**0.100**") == std::string::npos);
  CHECK(md.find("| C | **1.000** / **0.1000** | 1.100 (1/2) / **0.1000** (1/2) | - / - |") != std::string::npos);
  CHECK(md.find("| geometric | +5.0% [+3.3%..+5.0%]") != std::string::npos);
  CHECK(md.find("## Preset `hard`") != std::string::npos);
}

TEST_CASE("Report tables: a baseline nobody ran falls back to the first learner", "[tools][report]") {
  std::vector<Run> runs = {run("A", "real", 0, "multiview", 2.0, 0.1, 0.01), run("A", "real", 0, "geometric", 1.0, 0.1, 0.01)};
  const auto t = build_tables(runs, "uniform");
  REQUIRE(t.size() == 1);
  CHECK(t[0].baseline == "geometric");
  CHECK(t[0].change.at("multiview").mean[kF2fTrans] == Approx(100.0));
  // Nor an oracle: a ceiling is never the baseline.
  CHECK(build_tables({run("A", "real", 0, "oracle", 1.0, 0.1, 0.01), run("A", "real", 0, "quality", 1.0, 0.1, 0.01)}, "uniform")[0].baseline ==
        "quality");
  // One learner: no baseline, no changes.
  const auto one = build_tables({run("A", "real", 0, "uniform", 1.0, 0.1, 0.01)}, "uniform");
  CHECK(one[0].baseline.empty());
  CHECK(one[0].change.empty());
}
