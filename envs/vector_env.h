// N copies of an env stepped in lockstep, with their buffers laid side by side.
//
// Seeding rule: episode k of copy i is reset with derive_seed(seed, i, k) (i counts
// from VectorEnvOptions::first_copy), so an
// episode is a pure function of (seed, copy, episode index) and a run restarted at
// an episode boundary with the same counters replays exactly.
//
// With auto_reset, a copy whose episode ends is reset at once and its statistics
// are queued; without it, finished copies idle until reset_all() (episode batches).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "envs/env.h"

namespace utopia::envs {

struct EpisodeStats {
  int env_index = 0;
  int64_t episode_index = 0;  // per copy
  double episode_return = 0.0;
  int length = 0;
  bool won = false;
  bool truncated = false;
};

struct VectorEnvOptions {
  int num_envs = 1;
  uint64_t seed = 0;
  bool auto_reset = false;
  // The seeding index of copy 0: a rank of a data-parallel run steps copies
  // first_copy .. first_copy + num_envs - 1 of the run's whole set.
  int first_copy = 0;
};

class VectorEnv {
 public:
  VectorEnv(const EnvMaker& make_env, VectorEnvOptions options);

  const EnvSpec& spec() const { return envs_.front()->spec(); }
  int size() const { return static_cast<int>(envs_.size()); }

  // Starts the next episode in every copy.
  void reset_all();
  // `actions`: num_envs x n_agents; rows of finished copies are ignored. Throws
  // InvalidActionError for a wrong count or an action a copy cannot take.
  void step(const std::vector<int64_t>& actions);

  // Buffers, row-major: obs num_envs x n_agents x obs_dim, state num_envs x state_dim,
  // avail num_envs x n_agents x n_actions. A finished copy keeps its last values.
  const std::vector<float>& obs() const { return obs_; }
  const std::vector<float>& state() const { return state_; }
  const std::vector<uint8_t>& avail_actions() const { return avail_; }
  // Of the last step: reward, and whether the copy's episode ended (terminated/truncated).
  const std::vector<float>& rewards() const { return rewards_; }
  const std::vector<uint8_t>& terminated() const { return terminated_; }
  const std::vector<uint8_t>& truncated() const { return truncated_; }
  // 1 while a copy's episode runs (always 1 with auto_reset).
  const std::vector<uint8_t>& running() const { return running_; }
  bool any_running() const;

  // Statistics of the episodes finished since the last call.
  std::vector<EpisodeStats> take_finished();

  // Episodes started per copy; saved in checkpoints.
  const std::vector<int64_t>& episode_counters() const { return episode_counters_; }
  void set_episode_counters(std::vector<int64_t> counters);

  Env& env(int i) { return *envs_[static_cast<size_t>(i)]; }

 private:
  void begin_reset_one(int i);
  void finish_reset_one(int i);
  void read_buffers(int i);

  VectorEnvOptions options_;
  std::vector<std::unique_ptr<Env>> envs_;
  std::vector<float> obs_, state_, rewards_;
  std::vector<uint8_t> avail_, terminated_, truncated_, running_;
  std::vector<int64_t> episode_counters_;
  std::vector<EpisodeStats> current_, finished_;
  std::vector<int> to_reset_;  // copies whose episode ended in this step
};

}  // namespace utopia::envs
