#include "utopia/runner/episode_runner.h"

#include <algorithm>

namespace utopia::runner {

EpisodeRunner::EpisodeRunner(const envs::EnvMaker& make_env, int num_envs, uint64_t seed)
    : envs_(make_env, {num_envs, seed, /*auto_reset=*/false}) {}

BatchResult EpisodeRunner::run(algos::Algorithm& algorithm, int64_t env_steps, bool explore,
                               data::EpisodeBatch* record) {
  const envs::EnvSpec& s = envs_.spec();
  const int num_envs = envs_.size();
  const size_t obs_row = static_cast<size_t>(s.n_agents * s.obs_dim);
  const size_t avail_row = static_cast<size_t>(s.n_agents * s.n_actions);
  const size_t state_row = static_cast<size_t>(s.state_dim);
  const size_t limit = static_cast<size_t>(s.episode_limit);
  if (record)
    record->resize({s.n_agents, s.obs_dim, s.state_dim, s.n_actions, s.episode_limit}, num_envs);

  // Copies the current obs/state/avail of env e into time slot t of the record.
  auto store_observation = [&](size_t e, size_t t) {
    const size_t slot = e * (limit + 1) + t;
    std::copy_n(envs_.obs().begin() + static_cast<std::ptrdiff_t>(e * obs_row), obs_row,
                record->obs.begin() + static_cast<std::ptrdiff_t>(slot * obs_row));
    std::copy_n(envs_.state().begin() + static_cast<std::ptrdiff_t>(e * state_row), state_row,
                record->state.begin() + static_cast<std::ptrdiff_t>(slot * state_row));
    std::copy_n(envs_.avail_actions().begin() + static_cast<std::ptrdiff_t>(e * avail_row),
                avail_row, record->avail.begin() + static_cast<std::ptrdiff_t>(slot * avail_row));
  };

  envs_.reset_all();
  algorithm.begin_episodes(num_envs);
  BatchResult result;
  std::vector<uint8_t> was_running;
  for (size_t t = 0; envs_.any_running(); ++t) {
    if (record)
      for (size_t e = 0; e < static_cast<size_t>(num_envs); ++e)
        if (envs_.running()[e]) store_observation(e, t);
    algorithm.act(envs_.obs().data(), envs_.avail_actions().data(), num_envs, env_steps, explore,
                  actions_);
    was_running = envs_.running();
    envs_.step(actions_);
    for (size_t e = 0; e < static_cast<size_t>(num_envs); ++e) {
      if (!was_running[e]) continue;
      ++result.env_steps;
      if (!record) continue;
      const size_t step = e * limit + t;
      std::copy_n(actions_.begin() + static_cast<std::ptrdiff_t>(e * s.n_agents), s.n_agents,
                  record->actions.begin() + static_cast<std::ptrdiff_t>(step * s.n_agents));
      record->reward[step] = envs_.rewards()[e];
      record->terminated[step] = envs_.terminated()[e] ? 1.0f : 0.0f;
      record->filled[step] = 1.0f;
      record->length[e] = static_cast<int64_t>(t + 1);
      if (!envs_.running()[e]) store_observation(e, t + 1);  // the final observation
    }
  }
  result.episodes = envs_.take_finished();
  std::sort(result.episodes.begin(), result.episodes.end(),
            [](const auto& a, const auto& b) { return a.env_index < b.env_index; });
  return result;
}

}  // namespace utopia::runner
