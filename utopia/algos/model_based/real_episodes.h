// The episodes the actor collected since the last update on real data, with what acting
// saw at each step: the actor's input, the log-probability of the action taken and the
// model state the critic values (behaviour.real_episodes: an on-policy PPO update on the
// real env's episodes beside the imagined ones).
#pragma once

#include <cstdint>
#include <vector>

#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>
#include <torch/types.h>

namespace utopia::data {
struct EpisodeBatch;
}

namespace utopia::algos {

// Padded to the longest episode; E episodes, T steps.
struct RealEpisodeBatch {
  torch::Tensor actor_inputs;  // [E, T, N, O] as acted on (no agent id; O: RealEpisodeShape)
  torch::Tensor log_probs;     // [E, T, N] of the actions taken, under the acting policy
  torch::Tensor features;      // [E, T, F] the posterior model state at each step
  torch::Tensor actions;       // [E, T, N] int64
  torch::Tensor unavailable;   // [E, T, N, A] bool
  torch::Tensor reward;        // [E, T]
  torch::Tensor terminated;    // [E, T] 1 where the task ended (not the time limit)
  torch::Tensor filled;        // [E, T] 1 for real steps
  torch::Tensor last;          // [E] int64, each episode's last step
};

struct RealEpisodeShape {
  // obs_dim: the width of what the actor acts on, without the agent id.
  int64_t n_agents = 0, obs_dim = 0, n_actions = 0, feature_dim = 0, limit = 0;
};

class RealEpisodes {
 public:
  explicit RealEpisodes(RealEpisodeShape shape) : shape_(shape) {}

  // A new batch of `num_envs` episodes starts.
  void begin(int64_t num_envs);
  // What the actor saw and did at `step` of the current batch: inputs [E, N, O],
  // log_probs [E, N], features [E, F].
  void record(int64_t step, const torch::Tensor& inputs, const torch::Tensor& log_probs,
              const torch::Tensor& features);
  // A step of the current batch was not the actor's (prefill's uniform actions, greedy
  // evaluation): the batch is not kept.
  void discard() { keep_ = false; }
  // Keeps the batch's episodes (when no step was discarded) with their real rewards,
  // actions and masks.
  void finish(const data::EpisodeBatch& batch);

  int64_t pending() const { return static_cast<int64_t>(episodes_.size()); }
  // Every pending episode, padded; pending() is 0 after.
  RealEpisodeBatch take();

  void save(torch::serialize::OutputArchive& archive) const;
  // Checkpoints without the keys hold none pending.
  void load(torch::serialize::InputArchive& archive);

 private:
  struct Episode {
    torch::Tensor inputs, log_probs, features, actions, unavailable, reward;  // [T, ...]
    bool terminated = false;
  };
  RealEpisodeShape shape_;
  torch::Tensor inputs_, log_probs_, features_;  // the current batch, [E, limit, ...]
  bool keep_ = false;
  std::vector<Episode> episodes_;
};

}  // namespace utopia::algos
