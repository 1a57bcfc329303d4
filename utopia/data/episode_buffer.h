// Episode replay buffer (PyMARL's ReplayBuffer): a ring of whole padded episodes,
// sampled uniformly without replacement.
#pragma once

#include <cstdint>
#include <random>
#include <vector>

#include <torch/types.h>

#include "utopia/data/episode_batch.h"

namespace torch::serialize {
class OutputArchive;
class InputArchive;
}  // namespace torch::serialize

namespace utopia::data {

// A sampled batch, cut to the longest episode in it. T = that length.
struct EpisodeTensors {
  torch::Tensor obs;         // [B, T+1, N, obs_dim] float
  torch::Tensor state;       // [B, T+1, state_dim] float
  torch::Tensor avail;       // [B, T+1, N, n_actions] bool
  torch::Tensor actions;     // [B, T, N] int64
  torch::Tensor reward;      // [B, T] float
  torch::Tensor terminated;  // [B, T] float
  torch::Tensor filled;      // [B, T] float
};

// `count` distinct values of 0..n-1, uniformly: a partial Fisher-Yates shuffle (the first
// `count` draws of a full one). count <= n.
std::vector<int64_t> sample_without_replacement(int64_t n, int64_t count, std::mt19937_64& rng);

class EpisodeBuffer {
 public:
  EpisodeBuffer(EpisodeShape shape, int64_t capacity);

  // Stores the batch's episodes in ring order, overwriting the oldest; returns the slots
  // written, one per episode in batch order (side data kept per slot follows these).
  std::vector<int64_t> insert(const EpisodeBatch& batch);
  int64_t size() const { return size_; }
  int64_t capacity() const { return capacity_; }
  bool can_sample(int64_t batch_size) const { return size_ >= batch_size; }
  EpisodeTensors sample(int64_t batch_size, std::mt19937_64& rng) const;
  // The given episodes (slots), cut to the longest of them.
  EpisodeTensors gather(const std::vector<int64_t>& slots) const;

  // Writes the steps the filled slots hold, packed: rows t <= length of the per-observation
  // fields and t < length of the per-step ones (episodes are stored padded to the limit,
  // so on MMM2 this is several times smaller than the slots). Saving copies the packed
  // rows once; loading scatters them back into zeroed slots. Checkpoints that hold the
  // slots unpacked (earlier builds) load too.
  void save(torch::serialize::OutputArchive& archive) const;
  void load(torch::serialize::InputArchive& archive);

 private:
  void reserve(int64_t episodes);
  // The stored tensors by checkpoint key (handles sharing the buffer's storage); per
  // observation fields have max_steps + 1 rows per slot, the others max_steps.
  struct Field {
    const char* key;
    torch::Tensor tensor;
    bool per_observation;
  };
  std::vector<Field> fields() const;

  EpisodeShape shape_;
  int64_t capacity_;
  int64_t size_ = 0;
  int64_t next_ = 0;
  torch::Tensor obs_, state_, avail_, actions_, reward_, terminated_, filled_, length_;
};

}  // namespace utopia::data
