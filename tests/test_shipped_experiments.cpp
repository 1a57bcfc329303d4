// Every shipped experiment file is valid and runs end to end at a tiny budget.
#include <cstdlib>
#include <filesystem>
#include <map>
#include <string>

#include <catch2/catch.hpp>

#include "run_test_util.h"
#include "utopia/bench/suite.h"
#include "utopia/core/checkpoint_file.h"
#include "utopia/core/metrics.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/compute_info.h"
#include "utopia/runner/evaluate.h"
#include "utopia/runner/run_dir.h"
#include "utopia/runner/trainer.h"

using namespace utopia;
namespace fs = std::filesystem;

namespace {

// An external env whose server needs a package this machine may lack (StarCraft II's
// SMAC, SMAClite, PettingZoo) runs only where Python can import it; the file is
// parsed (every key checked) either way.
bool server_available(const runner::Experiment& x) {
  if (x.env_name != "external") return true;
  static const std::map<std::string, std::string> module_of = {
      {"smac", "smac.env"}, {"smaclite", "smaclite"}, {"pettingzoo", "pettingzoo"}};
  const auto& command = x.config["env"]["command"];
  for (size_t i = 0; i + 1 < command.size(); ++i) {
    auto it = module_of.find(command[i + 1].get<std::string>());
    if (command[i] == "utopia_env" && it != module_of.end())
      return std::system(("python3 -c 'import " + it->second + "' 2> /dev/null").c_str()) == 0;
  }
  return true;
}

// The suite at `path` loads under `preset`, with a description and at least one cell.
void require_valid_suite(const fs::path& path, const std::string& preset) {
  INFO("suite " << path.string() << ", preset " << preset);
  bench::Suite suite = bench::load_suite(path.string(), {}, preset);
  REQUIRE_FALSE(suite.description.empty());
  REQUIRE_FALSE(suite.cells.empty());
}

}  // namespace

TEST_CASE("every shipped experiment file runs at a tiny budget", "[runner][experiments]") {
  std::vector<fs::path> files;
  for (const auto& entry :
       fs::recursive_directory_iterator(fs::path(UTOPIA_SOURCE_DIR) / "experiments"))
    if (entry.path().extension() == ".json" && entry.path().parent_path().filename() != "suites")
      files.push_back(entry.path());
  std::sort(files.begin(), files.end());
  REQUIRE(files.size() >= 6);
  for (const auto& file : files) {
    INFO("experiment " << file.string());
    std::vector<std::string> tiny = {"train.env_steps=300",     "train.episodes=0",
                                     "eval.interval=150",       "eval.episodes=2",
                                     "checkpoint.interval=200", "log.progress=\"off\""};
    auto x = runner::load_experiment(file.string(), tiny);
    if (x.algo_name == "utopia" || x.algo_name == "dreamer_ma") {
      // A few updates of every part, not the file's training schedule.
      for (const char* s : {"algo.prefill_steps=100", "algo.model_updates_per_step=0.02",
                            "algo.behaviour_updates_per_step=0.02", "algo.behaviour.starts=32"})
        tiny.emplace_back(s);
      x = runner::load_experiment(file.string(), tiny);
    }
    REQUIRE_FALSE(x.description.empty());
    if (!server_available(x)) {
      WARN("not run (its env server's Python package is not installed): " << file.string());
      continue;
    }
    std::string dir = test::fresh_dir("shipped_" + file.stem().string());
    runner::TrainerOptions options;
    options.quiet = true;
    auto result = runner::train(x, dir, options);
    REQUIRE(result.finished);
    for (const char* key : {"env_steps", "episodes", "wall_seconds", "sps", "eval_return_mean",
                            "eval_return_std", "eval_win_rate", "eval_end_step_mean"})
      REQUIRE(result.summary.contains(key));
    REQUIRE(result.summary["env_steps"].get<int64_t>() >= 300);
    REQUIRE(fs::exists(fs::path(dir) / "config.json"));
    REQUIRE(fs::exists(fs::path(dir) / "summary.json"));
    REQUIRE(fs::exists(fs::path(dir) / "metrics.csv"));
    REQUIRE(fs::exists(fs::path(dir) / "log.txt"));
    // The log records what did the arithmetic (the run's threads are still set).
    REQUIRE(test::read_text((fs::path(dir) / "log.txt").string())
                .find("  compute: " + runner::describe_compute() + "\n") != std::string::npos);
    auto rows = read_metrics_jsonl((fs::path(dir) / "metrics.jsonl").string());
    REQUIRE(rows.size() >= 1);  // one batch of many parallel episodes may pass the whole budget
    REQUIRE(std::isfinite(rows.back().at("eval/return_mean")));
    // The saved policy evaluates as `utopia eval` would.
    auto checkpoints = list_checkpoints((fs::path(dir) / "checkpoints").string());
    REQUIRE_FALSE(checkpoints.empty());
    auto algorithm = x.make_algorithm(x.make_env()->spec(), 0);
    runner::load_algorithm(checkpoints.back().path, x.config, *algorithm);
    auto ev = runner::evaluate(*algorithm, x.make_env, 2, runner::eval_seed(x.train.seed));
    REQUIRE(ev.return_mean == Approx(result.summary["eval_return_mean"].get<double>()));
  }
}

TEST_CASE("every shipped suite validates every cell under each preset", "[bench][experiments]") {
  int suites = 0;
  for (const auto& entry :
       fs::directory_iterator(fs::path(UTOPIA_SOURCE_DIR) / "experiments" / "suites")) {
    if (entry.path().extension() != ".json") continue;
    ++suites;
    for (const char* preset : {"quick", "full"}) require_valid_suite(entry.path(), preset);
  }
  REQUIRE(suites >= 6);
}

// The suites docs/results.md cites are the commands that reproduce its figures: each must
// still parse and expand under every preset it defines.
TEST_CASE("every recorded results suite validates every cell under each of its presets",
          "[bench][experiments]") {
  int suites = 0;
  for (const auto& entry :
       fs::directory_iterator(fs::path(UTOPIA_SOURCE_DIR) / "docs" / "results")) {
    const fs::path path = entry.path() / "suite.json";
    if (!fs::exists(path)) continue;
    ++suites;
    const auto presets = runner::read_json_file(path.string()).at("presets");
    REQUIRE_FALSE(presets.empty());
    for (const auto& [preset, unused] : presets.items()) require_valid_suite(path, preset);
  }
  REQUIRE(suites >= 30);
}
