// Options of MAPPO and IPPO. Defaults follow the MAPPO code (marlbenchmark/on-policy,
// config.py): rmappo with GRU 64, Adam 5e-4 (eps 1e-5), 15 PPO epochs, 1 mini-batch,
// clip 0.2, entropy 0.01, clipped Huber value loss (delta 10), grad-norm clip 10,
// GAE 0.95, gamma 0.99, ValueNorm on, input LayerNorm, orthogonal init, constant
// learning rate. One default differs: recurrent training runs on whole episodes
// (data_chunk_length 0, back-propagation through the whole episode, which the toy
// files were measured with); the reference cuts 10-step chunks, as the smacsim files do.
#pragma once

#include <cstdint>
#include <string>

#include "utopia/algos/ppo/ppo_options.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

// What the critic sees (besides the agent id).
enum class CriticInput {
  state,           // MAPPO: the env's global state
  agent_specific,  // MAPPO's "AS" state: the global state and the agent's own observation
  observation,     // IPPO (name "ippo"): the agent's own observation
};

struct MappoOptions {
  CriticInput critic_input = CriticInput::state;  // "critic_input": state | agent_specific
  bool recurrent = true;                          // GRU actor and critic (rmappo); false: MLPs
  int64_t hidden = 64;
  bool layer_norm_input = true;
  bool agent_id = true;  // one-hot agent id appended to actor and critic inputs
  double lr = 5e-4;
  double critic_lr = 5e-4;
  double optim_eps = 1e-5;
  // Epochs, mini-batches (over chunks or whole episodes), clipping, losses, GAE.
  PpoOptions ppo;
  // Recurrent training cuts each agent's episode into chunks of this many steps, each
  // started from the hidden state the acting parameters reach there (the reference's
  // data_chunk_length, 10 there); 0: whole episodes. MLPs ignore it.
  int64_t data_chunk_length = 0;
  bool value_norm = true;
  // With value_norm: rescale the critic's output layer whenever the statistics move, so
  // its denormalised outputs are unchanged (PopArt, the reference's use_popart).
  bool popart = false;
};

// Reads the `algo` section for `name` ("mappo" or "ippo").
MappoOptions parse_mappo_options(ConfigReader& config, const std::string& name);

}  // namespace utopia::algos
