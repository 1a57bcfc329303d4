// Options of MAPPO and IPPO. Defaults follow the MAPPO code (marlbenchmark/on-policy,
// config.py): rmappo with GRU 64, Adam 5e-4 (eps 1e-5), 15 PPO epochs, 1 mini-batch,
// clip 0.2, entropy 0.01, clipped Huber value loss (delta 10), grad-norm clip 10,
// GAE 0.95, gamma 0.99, ValueNorm on, input LayerNorm, orthogonal init.
#pragma once

#include <cstdint>
#include <string>

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

struct MappoOptions {
  bool centralised_critic = true;  // MAPPO: V(state, agent id); IPPO (name "ippo"): V(own obs)
  bool recurrent = true;           // GRU actor and critic (rmappo); false: MLPs
  int64_t hidden = 64;
  bool layer_norm_input = true;
  bool agent_id = true;  // one-hot agent id appended to actor and critic inputs
  double lr = 5e-4;
  double critic_lr = 5e-4;
  double optim_eps = 1e-5;
  int64_t ppo_epochs = 15;
  int64_t num_mini_batch = 1;  // over episodes (whole episodes are the recurrent chunks)
  double clip = 0.2;
  double value_clip = 0.2;
  double huber_delta = 10.0;  // 0: squared error
  double entropy_coef = 0.01;
  double value_coef = 1.0;
  double grad_clip = 10.0;
  double gamma = 0.99;
  double gae_lambda = 0.95;
  bool value_norm = true;
};

// Reads the `algo` section for `name` ("mappo" or "ippo").
MappoOptions parse_mappo_options(ConfigReader& config, const std::string& name);

}  // namespace utopia::algos
