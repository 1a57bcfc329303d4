#include "utopia/runner/episode_runner.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <fmt/format.h>

namespace utopia::runner {

EpisodeRunner::EpisodeRunner(const envs::EnvMaker& make_env, int num_envs, uint64_t seed,
                             int first_copy)
    : envs_(make_env, {num_envs, seed, /*auto_reset=*/false, first_copy}) {}

BatchResult EpisodeRunner::run(algos::Algorithm& algorithm, int64_t env_steps, bool explore,
                               data::EpisodeBatch* record) {
  const envs::EnvSpec& s = envs_.spec();
  const int num_envs = envs_.size();
  const size_t obs_row = static_cast<size_t>(s.n_agents * s.obs_dim);
  const size_t avail_row = static_cast<size_t>(s.n_agents * s.n_actions);
  const size_t state_row = static_cast<size_t>(s.state_dim);
  const size_t limit = static_cast<size_t>(s.episode_limit);
  if (record) record->resize(data::EpisodeShape::of(s), num_envs);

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

  // A NaN or Inf from an env (an external one, usually) would train on garbage and end
  // with null losses: it stops the run here, naming where it came from.
  auto check_finite = [&](size_t e, size_t t, bool with_reward) {
    auto first_bad = [](const float* p, size_t n) -> std::ptrdiff_t {
      for (size_t i = 0; i < n; ++i)
        if (!std::isfinite(p[i])) return static_cast<std::ptrdiff_t>(i);
      return -1;
    };
    auto fail = [&](const std::string& field, float value) {
      throw std::runtime_error(fmt::format(
          "env \"{}\" (copy {}) returned a non-finite value ({}) in {} at step {} of its episode; "
          "stopping the run.",
          s.name, e, value, field, t));
    };
    const float* obs = envs_.obs().data() + e * obs_row;
    if (auto i = first_bad(obs, obs_row); i >= 0)
      fail(fmt::format("obs (agent {}, feature {})", i / s.obs_dim, i % s.obs_dim), obs[i]);
    const float* state = envs_.state().data() + e * state_row;
    if (auto i = first_bad(state, state_row); i >= 0)
      fail(fmt::format("state (feature {})", i), state[i]);
    if (with_reward && !std::isfinite(envs_.rewards()[e])) fail("reward", envs_.rewards()[e]);
  };

  envs_.reset_all();
  for (size_t e = 0; e < static_cast<size_t>(num_envs); ++e) check_finite(e, 0, false);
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
      check_finite(e, t + 1, true);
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
