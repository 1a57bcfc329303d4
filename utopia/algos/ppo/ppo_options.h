// The PPO options MAPPO/IPPO and the model-based learners' behaviour phase share, with
// MAPPO's reference key names (marlbenchmark/on-policy): one set of keys in both.
#pragma once

#include <cstdint>

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

struct PpoOptions {
  int64_t ppo_epochs = 15;
  int64_t num_mini_batch = 1;
  double clip = 0.2;
  double value_clip = 0.2;
  double huber_delta = 10.0;  // 0: squared error
  double entropy_coef = 0.01;
  double value_coef = 1.0;
  double grad_clip = 10.0;  // L2 norm, per network
  double gamma = 0.99;
  double gae_lambda = 0.95;
};

// Reads the keys above from `config` (a section), `defaults` where absent. Keys of
// earlier builds ("epochs", "minibatches") are refused with the new name.
PpoOptions parse_ppo_options(ConfigReader& config, const PpoOptions& defaults);

}  // namespace utopia::algos
