// Benchmark suites: grid expansion of a hand-written suite, bad suite files, and the
// statistics (IQM, percentile, stratified bootstrap, steps to a threshold) against
// hand-computed values.
#include <filesystem>
#include <fstream>
#include <sstream>

#include <catch2/catch.hpp>

#include "utopia/bench/report.h"
#include "utopia/bench/stats.h"
#include "utopia/bench/suite.h"
#include "utopia/core/errors.h"

using namespace utopia;

namespace {

const std::string kTinySuite = std::string(UTOPIA_SOURCE_DIR) + "/tests/bench/tiny_suite.json";

std::string write_suite(const std::string& name, const std::string& text) {
  const std::string path = (std::filesystem::temp_directory_path() / name).string();
  std::ofstream(path) << text;
  return path;
}

std::string error_of(const std::string& path) {
  try {
    bench::load_suite(path, {}, "quick");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("a suite expands into entries x axis values x seeds, preset applied", "[bench]") {
  bench::Suite quick = bench::load_suite(kTinySuite, {}, "quick");
  REQUIRE(quick.cells.size() == 8);  // 2 entries x 2 rewards x seeds {1, 2}
  const bench::Cell& first = quick.cells[0];
  REQUIRE(first.id == "QMIX/reward=20/seed1");
  REQUIRE(first.dir == "runs/QMIX/reward=20/seed1");
  REQUIRE(first.group() == "reward=20");
  REQUIRE(first.env_steps == 300);
  REQUIRE(first.config["env"]["goal_reward"] == 20);
  REQUIRE(first.config["train"]["seed"] == 1);
  REQUIRE(first.config["train"]["threads"] == 1);
  REQUIRE(first.config["eval"]["interval"] == 100);
  // The entry's sets, then the axis, then the preset, then one thread.
  REQUIRE(first.overrides == std::vector<std::string>{"checkpoint.interval=200", "eval.episodes=2",
                                                      "eval.interval=100", "env.goal_reward=20",
                                                      "train.env_steps=300", "train.threads=1"});
  REQUIRE(quick.cells[1].id == "QMIX/reward=20/seed2");
  REQUIRE(quick.cells[2].id == "QMIX/reward=1/seed1");
  REQUIRE(quick.cells[4].id == "VDN/reward=20/seed1");
  REQUIRE(quick.cells[4].config["algo"]["name"] == "vdn");
  REQUIRE(quick.report.budgets.empty());
  REQUIRE(quick.report.threshold == Approx(0.5));

  bench::Suite full = bench::load_suite(kTinySuite, {}, "full");
  REQUIRE(full.cells.size() == 12);  // the suite's seeds {1, 2, 3}
  REQUIRE(full.cells[0].env_steps == 600);
  REQUIRE(full.report.budgets == std::vector<int64_t>{300, 600});
  // A --set on the suite file, like an experiment file's.
  bench::Suite one_seed = bench::load_suite(kTinySuite, {"presets.quick.seeds=[5]"}, "quick");
  REQUIRE(one_seed.cells.size() == 4);
  REQUIRE(one_seed.cells[0].id == "QMIX/reward=20/seed5");
}

TEST_CASE("axes of named variants, value labels and per-entry preset overrides", "[bench]") {
  const std::string experiments = std::string(UTOPIA_SOURCE_DIR) + "/experiments/";
  bench::Suite suite = bench::load_suite(write_suite("suite_variants.json", R"({
        "entries": [{"label": "QMIX", "experiment": ")" + experiments + R"(mmdp_qmix.json"},
                    {"label": "UTOPIA", "experiment": ")" + experiments + R"(mmdp_utopia.json"}],
        "axes": [{"name": "noise", "variants": [
                   {"label": "none", "set": {"env.wrappers": []}},
                   {"label": "k=4", "set": {"env.wrappers": [{"name": "distractors", "k": 4}]}}]},
                 {"name": "reward", "key": "env.goal_reward", "values": [20, 1],
                  "labels": ["big", "small"]}],
        "presets": {"quick": {"set": {"train.env_steps": 100},
                              "set_for": {"UTOPIA": {"algo.prefill_steps": 50}}}}})"),
                                         {}, "quick");
  REQUIRE(suite.cells.size() == 8);  // 2 entries x 2 variants x 2 rewards x seed 1
  REQUIRE(suite.cells[0].id == "QMIX/noise=none/reward=big/seed1");
  REQUIRE(suite.cells[0].config["env"]["wrappers"].empty());
  REQUIRE(suite.cells[3].id == "QMIX/noise=k=4/reward=small/seed1");
  REQUIRE(suite.cells[3].config["env"]["wrappers"][0]["k"] == 4);
  REQUIRE(suite.cells[3].config["env"]["goal_reward"] == 1);
  REQUIRE(suite.cells[3].dir == "runs/QMIX/noise=k=4/reward=small/seed1");
  REQUIRE(suite.cells[4].label == "UTOPIA");
  REQUIRE(suite.cells[4].config["algo"]["prefill_steps"] == 50);
  REQUIRE(suite.cells[4].env_steps == 100);
}

TEST_CASE("bad suite files name the key and the file", "[bench]") {
  std::string e = error_of(write_suite("suite_unknown_key.json", R"({"entriez": []})"));
  REQUIRE_THAT(e, Catch::Contains("unknown config key \"entriez\"") &&
                      Catch::Contains("did you mean \"entries\"") &&
                      Catch::Contains("suite_unknown_key.json"));
  e = error_of(write_suite("suite_not_json.json", R"({"entries": [)"));
  REQUIRE_THAT(e, Catch::Contains("suite file \"") && Catch::Contains("suite_not_json.json") &&
                      Catch::Contains("is not valid JSON"));
  e = error_of(write_suite("suite_empty.json", R"({"entries": [], "presets": {"quick": {}}})"));
  REQUIRE_THAT(e, Catch::Contains("\"entries\" is missing or empty: the grid has no cells"));
  e = error_of(write_suite("suite_missing.json", R"({"entries": [{"label": "A",
      "experiment": "nowhere.json"}], "presets": {"quick": {}}})"));
  REQUIRE_THAT(e,
               Catch::Contains("cell A/seed1") && Catch::Contains("cannot open experiment file"));
  e = error_of(write_suite("suite_no_preset.json",
                           R"({"entries": [{"label": "A", "experiment": "x.json"}],
                               "presets": {"full": {}}})"));
  REQUIRE_THAT(e, Catch::Contains("no preset \"quick\": its presets are \"full\""));
  e = error_of(write_suite("suite_bad_cell.json",
                           "{\"entries\": [{\"label\": \"A\", \"experiment\": \"" +
                               std::string(UTOPIA_SOURCE_DIR) +
                               "/experiments/mmdp_qmix.json\", \"set\": {\"algo.lrr\": 1}}], "
                               "\"presets\": {\"quick\": {}}}"));
  REQUIRE_THAT(e, Catch::Contains("cell A/seed1") && Catch::Contains("\"algo.lrr\""));
}

TEST_CASE("IQM, percentile and standard deviation against hand-computed values", "[bench]") {
  // n = 8: floor(8 / 4) = 2 cut from each end -> mean of 3, 4, 5, 6.
  REQUIRE(bench::interquartile_mean({8, 1, 7, 2, 6, 3, 5, 4}) == Approx(4.5));
  // n = 5: one cut from each end -> mean of 2, 3, 10.
  REQUIRE(bench::interquartile_mean({100, 2, 3, 10, -50}) == Approx(5.0));
  // n = 3: nothing cut.
  REQUIRE(bench::interquartile_mean({1, 2, 6}) == Approx(3.0));
  // numpy.percentile([1, 2, 3, 4], 25) = 1.75, 97.5 -> 3.925.
  REQUIRE(bench::percentile({4, 3, 2, 1}, 25) == Approx(1.75));
  REQUIRE(bench::percentile({4, 3, 2, 1}, 97.5) == Approx(3.925));
  REQUIRE(bench::standard_deviation({2, 4, 4, 4, 5, 5, 7, 9}) == Approx(2.138089935));
}

TEST_CASE("the stratified bootstrap resamples within each task", "[bench]") {
  // Two tasks of two seeds; four resamples with scripted draws. Each resample draws two
  // indices per task: the pooled four scores' IQM (n = 4: one cut from each end).
  const std::vector<std::vector<double>> tasks = {{0, 10}, {100, 200}};
  const std::vector<size_t> draws = {0, 0, 0, 0,   // {0, 0, 100, 100} -> IQM 50
                                     1, 1, 1, 1,   // {10, 10, 200, 200} -> 105
                                     0, 1, 0, 1,   // {0, 10, 100, 200} -> 55
                                     1, 0, 1, 1};  // {10, 0, 200, 200} -> 105
  size_t next = 0;
  bench::IndexDraw draw = [&](size_t n) {
    REQUIRE(n == 2);
    return draws[next++];
  };
  bench::Interval ci = bench::bootstrap_iqm_interval(tasks, 4, draw, 0.5);
  REQUIRE(next == draws.size());
  // IQMs sorted {50, 55, 105, 105}: the 25th and 75th percentiles 53.75 and 105.
  REQUIRE(ci.low == Approx(53.75));
  REQUIRE(ci.high == Approx(105.0));
  // Seeded: the same interval each time, holding the IQM of the data; constant data give
  // a point.
  bench::Interval a = bench::bootstrap_iqm_interval({{1, 2, 3, 4, 5}}, 500, 7);
  bench::Interval b = bench::bootstrap_iqm_interval({{1, 2, 3, 4, 5}}, 500, 7);
  REQUIRE(a.low == b.low);
  REQUIRE(a.high == b.high);
  REQUIRE(a.low <= 3.0);
  REQUIRE(a.high >= 3.0);
  bench::Interval point = bench::bootstrap_iqm_interval({{2, 2, 2}}, 100, 1);
  REQUIRE(point.low == 2.0);
  REQUIRE(point.high == 2.0);
}

TEST_CASE("steps to a threshold on hand-made curves", "[bench]") {
  const std::vector<std::pair<int64_t, double>> rising = {
      {0, 0.1}, {5000, 0.6}, {10000, 0.95}, {15000, 0.85}, {20000, 1.0}};
  REQUIRE(bench::steps_to_threshold(rising, 0.9, true) == 10000);
  REQUIRE(bench::steps_to_threshold(rising, 0.1, true) == 0);
  REQUIRE_FALSE(bench::steps_to_threshold(rising, 1.01, true).has_value());
  // Lower is better (an end step reaching the optimum 5).
  const std::vector<std::pair<int64_t, double>> end_steps = {{200, 20}, {400, 7}, {600, 5}};
  REQUIRE(bench::steps_to_threshold(end_steps, 5, false) == 600);
  REQUIRE_FALSE(bench::steps_to_threshold({}, 5, false).has_value());
}

TEST_CASE("the worst evaluation after first reaching a threshold", "[bench]") {
  // Reaches 0.9 at 10K, then dips to 0.28 at 25K and recovers.
  const std::vector<std::pair<int64_t, double>> dipping = {
      {5000, 0.0}, {10000, 0.97}, {15000, 0.91}, {20000, 1.0}, {25000, 0.28}, {30000, 1.0}};
  REQUIRE(bench::worst_after_threshold(dipping, 0.9, true) == 0.28);
  // Up to a budget: the points past it do not count (20K holds 1.0, 15K 0.91).
  REQUIRE(bench::worst_after_threshold(dipping, 0.9, true, 20000) == 0.91);
  // The point that first reaches it does not count, so a curve that ends there has none.
  REQUIRE_FALSE(bench::worst_after_threshold(dipping, 0.9, true, 10000).has_value());
  REQUIRE_FALSE(bench::worst_after_threshold(dipping, 1.01, true).has_value());
  // Lower is better: the highest end step after the first 5.
  const std::vector<std::pair<int64_t, double>> end_steps = {
      {200, 20}, {400, 5}, {600, 7}, {800, 5}};
  REQUIRE(bench::worst_after_threshold(end_steps, 5, false) == 7);
  REQUIRE_FALSE(bench::worst_after_threshold({}, 5, false).has_value());
}

TEST_CASE("a report of a suite under way counts a running cell only where its figure is final",
          "[bench]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "utopia_test_report_partial";
  fs::remove_all(dir);
  // Label A: seed 1 finished (0.9 first at 200, a dip to 0.5 at 300), seed 2 running and
  // past the threshold (at 100), seed 3 running and below it. Win rates at steps 100-400.
  struct Run {
    uint64_t seed;
    std::vector<double> win;
    bool finished;
  };
  const std::vector<Run> runs = {
      {1, {0.2, 0.9, 0.5, 1.0}, true}, {2, {0.95, 0.7}, false}, {3, {0.1, 0.3, 0.4}, false}};
  nlohmann::json cells = nlohmann::json::array();
  for (const Run& r : runs) {
    const std::string rel = "runs/A/seed" + std::to_string(r.seed);
    fs::create_directories(dir / rel);
    std::ofstream metrics(dir / rel / "metrics.jsonl");
    for (size_t i = 0; i < r.win.size(); ++i)
      metrics << nlohmann::json{{"env_steps", 100 * (i + 1)}, {"eval/win_rate", r.win[i]}}.dump()
              << "\n";
    nlohmann::json summary = {{"finished", r.finished}};
    if (r.finished) summary.update({{"wall_seconds", 40.0}, {"sps", 10.0}});
    std::ofstream(dir / rel / "summary.json") << summary.dump();
    cells.push_back({{"id", "A/seed" + std::to_string(r.seed)},
                     {"label", "A"},
                     {"axes", nlohmann::json::array()},
                     {"seed", r.seed},
                     {"dir", rel}});
  }
  const nlohmann::json suite = {{"suite", "partial.json"},
                                {"description", "a suite under way"},
                                {"preset", "full"},
                                {"report",
                                 {{"metric", "eval/win_rate"},
                                  {"higher_is_better", true},
                                  {"budgets", {200, 0}},
                                  {"threshold_metric", ""},
                                  {"threshold", 0.9},
                                  {"bootstrap_resamples", 100}}},
                                {"cells", cells}};
  std::ofstream(dir / "suite.json") << suite.dump();
  bench::write_report(dir.string());

  std::ifstream in(dir / "summary.csv");
  std::string header, at_200, at_end;
  std::getline(in, header);
  std::getline(in, at_200);
  std::getline(in, at_end);
  REQUIRE(header ==
          "label,group,budget,n,mean,std,iqm,iqm_ci_low,iqm_ci_high,reached,"
          "median_steps_to_threshold,worst_after_threshold,mean_wall_seconds,mean_sps");
  // At 200: seeds 1-3 have passed it (0.9, 0.7, 0.3), mean 0.6333; 2 of the 2 that count
  // (seed 3 has neither reached it nor finished) reached 0.9, at 200 and 100, median 150;
  // the worst up to 200 after the threshold is seed 2's 0.7; wall time: seed 1's alone.
  CHECK(at_200.rfind("A,-,200,3,0.633333,", 0) == 0);
  CHECK(at_200.substr(at_200.find(",2/2,")) == ",2/2,150,0.7,40.0,10.0");
  // The end of each run: seed 1 alone (1.0), its worst after the threshold 0.5.
  CHECK(at_end.rfind("A,-,final,1,1,", 0) == 0);
  CHECK(at_end.substr(at_end.find(",2/2,")) == ",2/2,150,0.5,40.0,10.0");
  std::stringstream md;
  md << std::ifstream(dir / "results.md").rdbuf();
  CHECK(md.str().find("| A | 2/2, median 150; worst after it 0.5 (seed 1) |") != std::string::npos);
  CHECK(md.str().find("| A | 40 s, 10 SPS |") != std::string::npos);
  CHECK(md.str().find("2 of 3 cells have not finished.") != std::string::npos);
  fs::remove_all(dir);
}
