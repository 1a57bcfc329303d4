// A training checkpoint: the algorithm's whole state (modules, optimisers, replay,
// its generators), LibTorch's generator, and the trainer's counters and open
// metrics row. Checkpoints are taken between batches of episodes, and every
// episode's seed is a function of (seed, env, episode counter), so restoring the
// counters restores the envs exactly: no env state needs saving.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "utopia/algos/algorithm.h"

namespace utopia::runner {

struct TrainerState {
  int64_t env_steps = 0;
  int64_t episodes = 0;
  int64_t updates = 0;
  int64_t metrics_rows = 0;  // rows written to the metrics files
  int64_t next_eval = 0;
  int64_t next_log = 0;
  int64_t next_checkpoint = 0;
  double wall_seconds = 0.0;  // spent in all processes so far
  std::vector<int64_t> episode_counters;
  nlohmann::json open_row = nlohmann::json::object();  // sums of the metrics row being built
  nlohmann::json last_eval = nullptr;                  // the latest evaluation, for summaries
  nlohmann::json best_eval = nullptr;                  // best eval return and its first step
};

// `config` is the run's resolved config: a checkpoint refuses to load into another one
// (the budget, train.env_steps, may differ).
void save_checkpoint(const std::string& path, const nlohmann::json& config,
                     const TrainerState& state, const algos::Algorithm& algorithm);

// Throws CheckpointError naming the file when it is damaged or belongs to another config.
TrainerState load_checkpoint(const std::string& path, const nlohmann::json& config,
                             algos::Algorithm& algorithm);

// Loads only the algorithm (for `utopia eval`).
void load_algorithm(const std::string& path, algos::Algorithm& algorithm);

}  // namespace utopia::runner
