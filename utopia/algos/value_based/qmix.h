// QMIX, VDN and IQL (one learner, three mixers), after PyMARL's QLearner: recurrent
// agents with shared parameters, epsilon-greedy acting, episode replay, double Q,
// target networks (hard or soft), optional TD(lambda) targets, masked actions.
#pragma once

#include <memory>
#include <random>

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

#include "envs/env.h"
#include "modules/qmix_mixer.h"
#include "modules/recurrent_agent.h"
#include "utopia/algos/algorithm.h"
#include "utopia/algos/value_based/qmix_options.h"
#include "utopia/data/episode_buffer.h"

namespace utopia::algos {

class Qmix final : public Algorithm {
 public:
  Qmix(const envs::EnvSpec& spec, QmixOptions options, uint64_t seed);

  void begin_episodes(int num_envs) override;
  void act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps, bool explore,
           std::vector<int64_t>& actions) override;
  void observe(const data::EpisodeBatch& batch) override;
  std::vector<MetricRow> train(int64_t env_steps, int64_t episodes) override;
  std::vector<std::string> metric_names() const override;
  void save(torch::serialize::OutputArchive& archive) const override;
  void load(torch::serialize::InputArchive& archive) override;
  std::vector<float> parameter_snapshot() const override;
  void join(distributed::Group& group) override;

  const QmixOptions& options() const { return options_; }

 private:
  int64_t input_dim() const;
  // obs [B, T, N, O], actions [B, T-1, N] (the previous actions) -> agent inputs [B*N, T, in]
  torch::Tensor sequence_inputs(const torch::Tensor& obs, const torch::Tensor& actions) const;
  // Per-agent values to team values: [B, T, N] -> [B, T] (IQL keeps [B, T, N]).
  torch::Tensor mix(modules::QmixMixer& mixer, const torch::Tensor& qs,
                    const torch::Tensor& states);
  MetricRow update(const data::EpisodeTensors& batch, int64_t env_steps);

  QmixOptions options_;
  int64_t n_agents_, n_actions_, obs_dim_, state_dim_;
  modules::RecurrentAgent agent_{nullptr}, target_agent_{nullptr};
  modules::QmixMixer mixer_{nullptr}, target_mixer_{nullptr};
  std::unique_ptr<torch::optim::Optimizer> optimizer_;
  std::vector<torch::Tensor> parameters_;
  data::EpisodeBuffer buffer_;
  std::mt19937_64 rng_;  // exploration and replay sampling

  // Acting state of the current batch of episodes.
  torch::Tensor hidden_;
  std::vector<int64_t> last_actions_;
  std::vector<float> act_inputs_;

  int64_t updates_ = 0;
  distributed::Group* group_ = nullptr;  // data parallel (join); null: one process
  int64_t last_target_update_episode_ = 0;
};

}  // namespace utopia::algos
