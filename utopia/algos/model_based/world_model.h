// The world model on purified global states (section 4 of the design): an embedding
// of s^ = concat_i o^_i (one MLP on the whole state, or Dreamer-MA's encoder shared by
// the agents with the latents concatenated), the RSSM, and the heads: per-agent
// purified-observation decoder, reward on (model state, joint action) as symlog
// two-hot (or MSE), continuation (Bernoulli) and available actions (Bernoulli per
// action, per agent, given its last action).
#pragma once

#include <cstdint>

#include <torch/nn/module.h>
#include "modules/batch_noise.h"

#include "modules/agent_head.h"
#include "modules/mlp.h"
#include "modules/rssm.h"
#include "modules/two_hot.h"
#include "utopia/algos/model_based/model_based_options.h"
#include "utopia/core/metrics.h"

namespace utopia::algos {

struct WorldModelShape {
  int64_t n_agents = 0, obs_dim = 0, n_actions = 0;
  bool per_agent_encoder = false;  // Dreamer-MA's shared encoder
};

// Sequences of whole episodes: T steps, T+1 observations.
struct WorldModelBatch {
  torch::Tensor s_hat;       // [B, T+1, N, O] purified, normalised
  torch::Tensor actions;     // [B, T, N, A] one-hot
  torch::Tensor reward;      // [B, T]
  torch::Tensor terminated;  // [B, T]
  torch::Tensor filled;      // [B, T]
  torch::Tensor avail;       // [B, T+1, N, A] float
};

struct WorldModelPass {
  torch::Tensor loss;
  modules::RssmSequence sequence;  // posterior states over t = 0..T
  torch::Tensor valid;             // [B, T+1] 1 where an observation exists
  torch::Tensor cont_target;       // [B, T+1] 0 at a terminal observation
  torch::Tensor prev_action;       // [B, T+1, N*A] the joint action before step t
  MetricRow metrics;
};

class WorldModelImpl : public torch::nn::Module {
 public:
  WorldModelImpl(const WorldModelConfig& config, WorldModelShape shape);

  torch::Tensor embed(const torch::Tensor& s_hat);  // [..., N, O] -> [..., E]
  torch::Tensor features(const torch::Tensor& deter, const torch::Tensor& stoch) const;
  torch::Tensor decode(const torch::Tensor& features);  // [..., F] -> [..., N, O]
  // [..., F], joint one-hot [..., N*A] -> predicted reward [...]
  torch::Tensor reward(const torch::Tensor& features, const torch::Tensor& joint_action);
  torch::Tensor cont_logit(const torch::Tensor& features);  // [..., F] -> [...]
  // [..., F], own last action one-hot [..., N, A] -> logits [..., N, A]
  torch::Tensor avail_logits(const torch::Tensor& features, const torch::Tensor& prev_action);

  WorldModelPass pass(const WorldModelBatch& batch, const modules::BatchNoise& noise);
  // Held-out one-step error: decoder output from the prior (before seeing step t)
  // against s^_t, mean squared error over the variance of s^, t >= 1.
  double one_step_error(const WorldModelBatch& batch, const modules::BatchNoise& noise);

  modules::Rssm rssm{nullptr};
  const WorldModelShape& shape() const { return shape_; }

 private:
  torch::Tensor agent_ids(const torch::Tensor& features) const;  // [..., F] -> [..., N, N]
  torch::Tensor reward_raw(const torch::Tensor& features, const torch::Tensor& joint_action);

  WorldModelConfig config_;
  WorldModelShape shape_;
  modules::TwoHot two_hot_;
  modules::Mlp encoder_{nullptr}, reward_{nullptr}, cont_{nullptr};
  modules::AgentHead decoder_{nullptr}, avail_{nullptr};
};
TORCH_MODULE(WorldModel);

// [B, T, N] int64 actions -> [B, T, N, A] one-hot float.
torch::Tensor one_hot_actions(const torch::Tensor& actions, int64_t n_actions);

}  // namespace utopia::algos
