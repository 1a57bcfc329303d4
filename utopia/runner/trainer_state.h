// The trainer's own state, typed: its counters, the schedule's next due steps, the
// metrics row being built and the evaluations a summary reports. All of it goes into
// every checkpoint (as JSON), so a resumed run continues exactly.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

#include "envs/vector_env.h"
#include "utopia/core/metrics.h"

namespace utopia::runner {

// Sums of the metrics row being built.
struct OpenRow {
  double return_sum = 0, length_sum = 0, wins = 0, episodes = 0;
  std::map<std::string, std::pair<double, double>> algo;  // name -> (sum, count)

  void add_episode(const envs::EpisodeStats& e);
  void add_update(const MetricRow& row);
  // Adds another rank's sums (a data-parallel run's row covers all ranks).
  void merge(const OpenRow& other);
  nlohmann::json to_json() const;
  static OpenRow from_json(const nlohmann::json& j);  // {} (older checkpoints): empty
};

// One greedy evaluation during training.
struct EvalRecord {
  int64_t env_steps = 0;
  int episodes = 0;
  double return_mean = 0, return_std = 0;
  std::optional<double> win_rate, end_step_mean;

  std::string describe() const;  // "return 1.00 ± 0.00, win rate 1.00"
  nlohmann::json to_json() const;
  static EvalRecord from_json(const nlohmann::json& j);
};

// The best evaluation return so far and the env step of its first occurrence.
struct BestEval {
  double return_mean = 0;
  int64_t env_steps = 0;
};

// A schedule clock (DreamerV3's `when.Every`): due once the env step count reaches
// `next`, which then moves past it by whole intervals.
struct DueClock {
  int64_t next = 0;
  bool due(int64_t now) const { return now >= next; }
  void advance(int64_t interval, int64_t now) {
    while (next <= now) next += interval;
  }
};

struct TrainerState {
  int64_t env_steps = 0;
  int64_t episodes = 0;
  int64_t updates = 0;
  int64_t metrics_rows = 0;  // rows written to the metrics files
  DueClock eval, log, checkpoint;
  double wall_seconds = 0.0;  // spent in all processes so far
  int world_size = 1;         // ranks of the run (a checkpoint resumes on as many)
  std::vector<int64_t> episode_counters;
  OpenRow open_row;
  std::optional<EvalRecord> last_eval;
  std::optional<BestEval> best_eval;

  nlohmann::json to_json() const;
  static TrainerState from_json(const nlohmann::json& j);
};

}  // namespace utopia::runner
