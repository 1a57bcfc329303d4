// MAPPO and IPPO (one learner; the critic's input is the switch), after the MAPPO
// code (marlbenchmark/on-policy): a shared actor with the agent id appended, recurrent
// or MLP; a critic on the global state (MAPPO; or MAPPO's agent-specific state: the
// global state and the agent's observation) or the agent's own observation (IPPO);
// GAE on the team reward; PPO clipping; clipped Huber value loss on ValueNorm'd
// targets (PopArt as an option); entropy bonus; masks for padding, dead agents and
// unavailable actions; recurrent training on whole episodes or on chunks of them; an
// optional linear learning-rate decay.
//
// Training runs on the batch of whole episodes just collected (on-policy): old log
// probabilities and values are recomputed from the same parameters that acted, so the
// rollout stores nothing but the episodes. An agent is dead (masked out of the losses)
// at a step where its only available action is the no-op (action 0), as in SMAC.
#pragma once

#include <memory>
#include <random>

#include <torch/optim/adam.h>

#include "envs/env.h"
#include "modules/policy_net.h"
#include "modules/value_normalizer.h"
#include "utopia/algos/algorithm.h"
#include "utopia/algos/mappo/mappo_options.h"

namespace utopia::algos {

class Mappo final : public Algorithm {
 public:
  Mappo(const envs::EnvSpec& spec, MappoOptions options, uint64_t seed);

  void begin_episodes(int num_envs) override;
  void act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps, bool explore,
           std::vector<int64_t>& actions) override;
  void observe(const data::EpisodeBatch& batch) override { batch_ = batch; }
  std::vector<MetricRow> train(int64_t env_steps, int64_t episodes) override;
  std::vector<std::string> metric_names() const override;
  void save(torch::serialize::OutputArchive& archive) const override;
  void load(torch::serialize::InputArchive& archive) override;
  std::vector<float> parameter_snapshot() const override;
  void join(distributed::Group& group) override;

 private:
  // obs [B, T, N, O] -> [B*N, T, O (+N)]; state [B, T, S] -> [B*N, T, S (+N)]
  torch::Tensor with_agent_id(const torch::Tensor& per_agent) const;
  torch::Tensor critic_inputs(const torch::Tensor& obs, const torch::Tensor& state) const;
  int64_t critic_input_dim() const;
  MetricRow update(const data::EpisodeBatch& batch, int64_t env_steps);

  MappoOptions options_;
  int64_t n_agents_, n_actions_, obs_dim_, state_dim_;
  modules::PolicyNet actor_{nullptr}, critic_{nullptr};
  modules::ValueNormalizer value_norm_{nullptr};
  std::unique_ptr<torch::optim::Adam> actor_optimizer_, critic_optimizer_;
  std::mt19937_64 rng_;  // action sampling and mini-batch shuffling
  data::EpisodeBatch batch_;
  torch::Tensor hidden_;
  std::vector<float> act_inputs_;
  std::vector<double> probs_;  // scratch of act()
  int64_t updates_ = 0;
  distributed::Group* group_ = nullptr;  // data parallel (join); null: one process
};

}  // namespace utopia::algos
