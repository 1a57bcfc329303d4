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
#include "utopia/runner/trainer_state.h"

namespace utopia::runner {

// `config` is the run's resolved config: a checkpoint refuses to load into another one
// (the budgets, train.env_steps and train.episodes, may differ).
void save_checkpoint(const std::string& path, const nlohmann::json& config,
                     const TrainerState& state, const algos::Algorithm& algorithm);

// What must match between a checkpoint and the run loading it, and between a suite's cell
// and its run directory: the resolved config without the budgets (train.env_steps,
// train.episodes), name, description, log and checkpoint settings.
nlohmann::json experiment_identity(nlohmann::json config);
// `ours` without the object keys, at any depth, that `older` lacks: keys added to the
// framework after `older` was written, which default to the behaviour it had, so a
// checkpoint of an earlier build still loads. (Whoever adds a key keeps that rule.)
nlohmann::json without_keys_absent_from(nlohmann::json ours, const nlohmann::json& older);
// The first key, as "train.seed", at which two configs differ (they must differ).
std::string first_differing_key(const nlohmann::json& a, const nlohmann::json& b);

// Throws CheckpointError naming the file when it is damaged or belongs to another config.
TrainerState load_checkpoint(const std::string& path, const nlohmann::json& config,
                             algos::Algorithm& algorithm);

// Loads only the algorithm (eval, digest, render, inspect-filter), refusing a checkpoint
// of another experiment config as load_checkpoint does.
void load_algorithm(const std::string& path, const nlohmann::json& config,
                    algos::Algorithm& algorithm);

}  // namespace utopia::runner
