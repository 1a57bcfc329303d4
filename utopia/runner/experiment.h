// An experiment: the validated, fully resolved contents of an experiment file.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "envs/env.h"
#include "utopia/algos/algorithm.h"

namespace utopia::runner {

struct TrainOptions {
  int64_t env_steps =
      200000;  // budget of environment steps (agent-steps count once); 0: evaluate only
  int64_t episodes =
      0;             // budget of training episodes as well (0: none), e.g. the 50-episode protocol
  int num_envs = 1;  // episodes collected side by side per batch
  uint64_t seed = 1;
  int threads = 1;  // LibTorch intra-op threads; 1 is fastest for small nets here
};

struct EvalOptions {
  int64_t interval = 10000;  // env steps between greedy evaluations
  int episodes = 32;
};

struct CheckpointOptions {
  int64_t interval = 50000;  // env steps between checkpoints (and one at the end)
  int keep = 3;              // newest checkpoints kept
  // Milestones in env steps: the earliest checkpoint at or past each is kept as well, so a
  // long run can keep, say, its 25K state for forks without keeping every checkpoint.
  std::vector<int64_t> keep_steps;
};

struct LogOptions {
  int64_t interval = 0;           // env steps between metrics rows; 0: the eval interval
  std::string progress = "auto";  // "auto" (redraw on a terminal), "plain", "off"
};

struct Experiment {
  std::string name;
  std::string description;
  nlohmann::json config;  // fully resolved: every key with its value, defaults included
  std::string env_name;
  std::string algo_name;
  envs::EnvMaker make_env;
  algos::AlgorithmMaker make_algorithm;
  TrainOptions train;
  EvalOptions eval;
  CheckpointOptions checkpoint;
  LogOptions log;
};

// Validates `input` strictly (unknown keys, types, ranges, required values) and
// resolves every default. Throws ConfigError.
Experiment parse_experiment(const nlohmann::json& input, const std::string& default_name);

// Loads a file (with `extends`), applies --set overrides then --seed, and parses it.
// Errors name the file.
Experiment load_experiment(const std::string& path, const std::vector<std::string>& overrides = {},
                           std::optional<uint64_t> seed = std::nullopt);

}  // namespace utopia::runner
