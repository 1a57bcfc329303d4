// A benchmark suite: experiment entries x axes x seeds, with budgets per named preset,
// expanded into cells (one run each). Suite files are validated like experiment files
// (`extends`, `--set`, unknown keys and types named with their path).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace utopia::bench {

// What the report computes: the metric at budgets, and the steps to a threshold.
struct ReportOptions {
  std::string metric = "eval/return_mean";  // a metrics column
  bool higher_is_better = true;
  std::vector<int64_t>
      budgets;  // env steps (the first evaluation at or past each); empty: the last
  std::optional<double> threshold;  // steps to reach it (>= or <=, by the above)
  std::string threshold_metric;     // "" = `metric`
  int bootstrap_resamples = 2000;
};

struct Cell {
  std::string id;     // "UTOPIA/reward=20/seed3": label, axis values, seed
  std::string label;  // the entry's
  // Axis name and the value's text, in the suite's order: the "env" of the tables.
  std::vector<std::pair<std::string, std::string>> axes;
  uint64_t seed = 1;
  std::string experiment;              // absolute path of the experiment file
  std::vector<std::string> overrides;  // PATH=VALUE, the entry's, the axes', the preset's
  std::string dir;                     // relative to the suite directory
  nlohmann::json config;               // the validated, resolved experiment
  int64_t env_steps = 0;               // its budgets, from `config`
  int64_t episodes = 0;
  std::string group() const;  // the axis values joined: "reward=20" ("-" without axes)
};

struct Suite {
  std::string path;
  std::string description;
  std::string preset;
  ReportOptions report;
  std::vector<Cell> cells;
};

// Loads and expands `path` under `preset`, validating every cell's experiment (so a bad
// suite fails before any run starts). Throws ConfigError naming the key and the file.
Suite load_suite(const std::string& path, const std::vector<std::string>& sets,
                 const std::string& preset);

// A file-system-safe form of a label or value.
std::string slug(const std::string& text);

}  // namespace utopia::bench
