// The PPO options MAPPO/IPPO and the model-based learners' behaviour phase share, with
// MAPPO's reference key names (marlbenchmark/on-policy): one set of keys in both.
#pragma once

#include <cstdint>

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

enum class EntropySchedule {
  constant,  // entropy_coef throughout
  linear,    // entropy_coef at env step 0 to entropy_final at entropy_decay_env_steps, then flat
};

enum class LrSchedule {
  constant,  // the learner's learning rates throughout
  linear,    // from their value at env step 0 to 0 at lr_decay_env_steps, then 0
};

struct PpoOptions {
  int64_t ppo_epochs = 15;
  int64_t num_mini_batch = 1;
  double clip = 0.2;
  double value_clip = 0.2;
  double huber_delta = 10.0;  // 0: squared error
  double entropy_coef = 0.01;
  EntropySchedule entropy_schedule = EntropySchedule::constant;
  double entropy_final = 0.0;
  int64_t entropy_decay_env_steps = 0;  // required (> 0) with the linear schedule
  // The actor's and the critic's learning rates (the learner holds their values).
  LrSchedule lr_schedule = LrSchedule::constant;
  int64_t lr_decay_env_steps = 0;  // required (> 0) with the linear schedule; usually the budget
  double value_coef = 1.0;
  double grad_clip = 10.0;  // L2 norm, per network
  double gamma = 0.99;
  double gae_lambda = 0.95;
};

// Reads the keys above from `config` (a section), `defaults` where absent. Keys of
// earlier builds ("epochs", "minibatches") are refused with the new name.
PpoOptions parse_ppo_options(ConfigReader& config, const PpoOptions& defaults);

// `start` at env step 0 to `end` at `end_env_steps` (> 0), linearly, then flat: the PPO
// learners' schedules (MAPPO's learning rate, the entropy coefficient).
double linear_schedule(double start, double end, int64_t env_steps, int64_t end_env_steps);

// The entropy coefficient after `env_steps` env steps under the options' schedule: a
// function of the env step count alone, so a resumed run continues it exactly.
double entropy_coef_at(const PpoOptions& options, int64_t env_steps);

// The factor on the learning rates after `env_steps` env steps under the options' schedule
// (1 when constant), a function of the step count alone, as entropy_coef_at.
double lr_factor_at(const PpoOptions& options, int64_t env_steps);

}  // namespace utopia::algos
