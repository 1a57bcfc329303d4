// The training loop: collect a batch of episodes, store it, train, evaluate, log,
// checkpoint; until the budget is spent or a stop is requested.
#pragma once

#include <cstdint>
#include <functional>
#include <string>

#include <nlohmann/json.hpp>

#include "utopia/runner/experiment.h"

namespace utopia::runner {

struct TrainerOptions {
  bool resume = false;  // continue from the latest checkpoint in the run directory
  bool quiet = false;   // no progress line and no log echo on stderr
  // Stops (with a checkpoint, as a signal would) before a batch once this returns
  // true for the current env step count. For tests of interruption and resume.
  std::function<bool(int64_t env_steps)> stop_when;
};

struct TrainResult {
  bool finished = false;   // the budget was reached (false: stopped, resumable)
  nlohmann::json summary;  // as written to summary.json
};

// Runs (or resumes) `experiment` in `run_dir`, which holds config.json, metrics.jsonl,
// metrics.csv, log.txt, checkpoints/ and summary.json.
TrainResult train(const Experiment& experiment, const std::string& run_dir,
                  const TrainerOptions& options = {});

// The metrics columns of a run, in file order.
std::vector<std::string> metric_columns(const std::vector<std::string>& algorithm_metrics,
                                        bool reports_win);

}  // namespace utopia::runner
