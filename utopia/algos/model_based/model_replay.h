// The model-based learners' replay: whole episodes (data::EpisodeBuffer) and, per slot,
// what training needs besides them, kept in step with the episodes by one owner:
//   - the model state h_t each step was acted on (the purifier's global context),
//     refreshed wherever a world-model pass sees the step again; only when the purifier
//     is conditioned on it (3m: 5,000 episodes x 61 steps x 128 floats = 156 MB else);
//   - the episode's discounted returns (the guidance value target), and the running
//     second moments of rewards and returns that scale the guidance targets.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <torch/types.h>

#include "utopia/data/episode_buffer.h"

namespace utopia::distributed {
class Group;
}

namespace utopia::algos {

class ModelReplay {
 public:
  // context_dim: floats of model state per step (0: none kept).
  ModelReplay(data::EpisodeShape shape, int64_t capacity, int64_t context_dim, double return_gamma);

  // Stores the batch's episodes with the model states they were acted on
  // ([E, T+1, context_dim] floats; ignored when context_dim is 0). Returns the slots
  // written, in batch order. With a group, the running moments take in the episodes of
  // all its ranks (each keeps its own episodes).
  std::vector<int64_t> insert(const data::EpisodeBatch& batch, const float* acted_context,
                              distributed::Group* group = nullptr);

  int64_t size() const { return episodes_.size(); }
  // Up to `count` distinct slots, uniformly (all of them, in order, when there are fewer).
  std::vector<int64_t> sample_slots(int64_t count, std::mt19937_64& rng) const;
  data::EpisodeTensors gather(const std::vector<int64_t>& slots) const;
  // [B, steps + 1, context_dim] and [B, steps] of the given slots.
  torch::Tensor context(const std::vector<int64_t>& slots, int64_t steps) const;
  torch::Tensor returns(const std::vector<int64_t>& slots, int64_t steps) const;
  // Overwrites the cached model states of `slots` with `deter` [B, L, context_dim] where
  // `valid` [B, L] is 1 (a no-op without a context).
  void refresh_context(const std::vector<int64_t>& slots, const torch::Tensor& deter,
                       const torch::Tensor& valid);
  // Root mean square of the rewards and of the returns seen (+ 1e-3).
  double reward_scale() const;
  double return_scale() const;

  // Under the keys "replay", "context_cache", "returns_cache", "reward_sum_sq",
  // "return_sum_sq", "reward_count".
  void save(torch::serialize::OutputArchive& archive) const;
  void load(torch::serialize::InputArchive& archive);

 private:
  data::EpisodeBuffer episodes_;
  int64_t limit_, context_dim_;
  double return_gamma_;
  torch::Tensor context_cache_;  // [rows, T+1, context_dim], grown as slots fill
  torch::Tensor returns_cache_;  // [rows, T]
  double reward_sum_sq_ = 0, return_sum_sq_ = 0, reward_count_ = 0;
};

}  // namespace utopia::algos
