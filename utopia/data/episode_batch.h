// A batch of whole episodes, padded to the episode limit, as the episode runner
// records them (plain buffers, no LibTorch). Time index t runs 0..limit; obs, state
// and avail have limit + 1 rows (the observation after the last step included).
#pragma once

#include <cstdint>
#include <vector>

#include "envs/env.h"

namespace utopia::data {

struct EpisodeShape {
  int n_agents = 0;
  int obs_dim = 0;
  int state_dim = 0;
  int n_actions = 0;
  int max_steps = 0;  // the episode limit

  static EpisodeShape of(const envs::EnvSpec& spec) {
    return {spec.n_agents, spec.obs_dim, spec.state_dim, spec.n_actions, spec.episode_limit};
  }
};

struct EpisodeBatch {
  EpisodeShape shape;
  int n_episodes = 0;
  std::vector<float> obs;         // [E, T+1, N, obs_dim]
  std::vector<float> state;       // [E, T+1, state_dim]
  std::vector<uint8_t> avail;     // [E, T+1, N, n_actions]
  std::vector<int64_t> actions;   // [E, T, N]
  std::vector<float> reward;      // [E, T]
  std::vector<float> terminated;  // [E, T]  1 where the task ended (not the time limit)
  std::vector<float> filled;      // [E, T]  1 for real steps
  std::vector<int64_t> length;    // [E]

  void resize(const EpisodeShape& s, int episodes) {
    shape = s;
    n_episodes = episodes;
    const size_t e = static_cast<size_t>(episodes), t = static_cast<size_t>(s.max_steps);
    const size_t n = static_cast<size_t>(s.n_agents);
    obs.assign(e * (t + 1) * n * static_cast<size_t>(s.obs_dim), 0.0f);
    state.assign(e * (t + 1) * static_cast<size_t>(s.state_dim), 0.0f);
    avail.assign(e * (t + 1) * n * static_cast<size_t>(s.n_actions), 0);
    actions.assign(e * t * n, 0);
    reward.assign(e * t, 0.0f);
    terminated.assign(e * t, 0.0f);
    filled.assign(e * t, 0.0f);
    length.assign(e, 0);
  }
};

}  // namespace utopia::data
