// The interface every algorithm implements (DreamerV3's agent contract, adapted to
// batches of episodes): act on a batch of envs, observe finished episodes, train,
// save and load its whole state. LibTorch stays out of this header.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "utopia/core/metrics.h"
#include "utopia/data/episode_batch.h"

namespace torch::serialize {
class OutputArchive;
class InputArchive;
}  // namespace torch::serialize

namespace utopia::envs {
struct EnvSpec;
}

namespace utopia::distributed {
class Group;
}

namespace utopia::algos {

class Algorithm {
 public:
  virtual ~Algorithm() = default;

  // A new batch of episodes starts in `num_envs` envs: recurrent state is cleared.
  virtual void begin_episodes(int num_envs) = 0;
  // obs [num_envs, N, obs_dim], avail [num_envs, N, n_actions] -> actions [num_envs * N].
  // explore: the behaviour policy at `env_steps` (e.g. epsilon-greedy); else greedy.
  virtual void act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps,
                   bool explore, std::vector<int64_t>& actions) = 0;
  // Stores finished episodes.
  virtual void observe(const data::EpisodeBatch& batch) = 0;
  // Trains as the schedule says after new data; returns the scalars of each update
  // made (none when not ready yet), named as in metric_names().
  virtual std::vector<MetricRow> train(int64_t env_steps, int64_t episodes) = 0;
  // Asked between the updates of a train() call that may run long (the model-based
  // learners'). When it answers true, train() returns the updates made so far and keeps
  // the rest of that batch's updates (saved with the state): the next train() call makes
  // them first, so a run stopped there and resumed equals the uninterrupted one.
  virtual void set_interrupt(std::function<bool()> /*interrupt*/) {}
  // The last train() call was interrupted before all of its updates.
  virtual bool updates_pending() const { return false; }
  virtual std::vector<std::string> metric_names() const = 0;

  virtual void save(torch::serialize::OutputArchive& archive) const = 0;
  virtual void load(torch::serialize::InputArchive& archive) = 0;
  // Every trainable parameter, flattened in a fixed order (for tests and digests).
  virtual std::vector<float> parameter_snapshot() const = 0;

  // Data parallelism over `group` (kept for the algorithm's life), before any training:
  // takes rank 0's parameters and shared statistics, then trains each update on its
  // share of the batch from its own replay, with gradients and batch statistics
  // averaged over the group, so every rank holds the same parameters after each step.
  // Its own randomness (acting, sampling) comes from the seed it was made with, which
  // differs per rank.
  virtual void join(distributed::Group& group) = 0;
};

// Builds an algorithm for an env, with its own seed for everything random in it.
using AlgorithmMaker =
    std::function<std::unique_ptr<Algorithm>(const envs::EnvSpec&, uint64_t seed)>;

}  // namespace utopia::algos
