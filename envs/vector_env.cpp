#include "envs/vector_env.h"

#include <algorithm>

#include <fmt/format.h>

#include "utopia/core/errors.h"
#include "utopia/core/rng.h"

namespace utopia::envs {

VectorEnv::VectorEnv(const EnvMaker& make_env, VectorEnvOptions options) : options_(options) {
  if (options_.num_envs < 1) throw std::invalid_argument("VectorEnv needs at least one env");
  for (int i = 0; i < options_.num_envs; ++i) envs_.push_back(make_env());
  const EnvSpec& s = spec();
  size_t n = static_cast<size_t>(options_.num_envs);
  obs_.assign(n * static_cast<size_t>(s.n_agents * s.obs_dim), 0.0f);
  state_.assign(n * static_cast<size_t>(s.state_dim), 0.0f);
  avail_.assign(n * static_cast<size_t>(s.n_agents * s.n_actions), 0);
  rewards_.assign(n, 0.0f);
  terminated_.assign(n, 0);
  truncated_.assign(n, 0);
  running_.assign(n, 0);
  episode_counters_.assign(n, 0);
  current_.resize(n);
}

void VectorEnv::read_buffers(int i) {
  const EnvSpec& s = spec();
  Env& e = *envs_[static_cast<size_t>(i)];
  e.write_obs(obs_.data() + static_cast<size_t>(i * s.n_agents * s.obs_dim));
  e.write_state(state_.data() + static_cast<size_t>(i * s.state_dim));
  e.write_avail_actions(avail_.data() + static_cast<size_t>(i * s.n_agents * s.n_actions));
}

void VectorEnv::begin_reset_one(int i) {
  auto idx = static_cast<size_t>(i);
  int64_t episode = episode_counters_[idx]++;
  envs_[idx]->begin_reset(derive_seed(options_.seed, static_cast<uint64_t>(options_.first_copy + i),
                                      static_cast<uint64_t>(episode)));
  current_[idx] = EpisodeStats{i, episode, 0.0, 0, false, false};
}

void VectorEnv::finish_reset_one(int i) {
  envs_[static_cast<size_t>(i)]->finish_reset();
  running_[static_cast<size_t>(i)] = 1;
  read_buffers(i);
}

void VectorEnv::reset_all() {
  for (int i = 0; i < size(); ++i) begin_reset_one(i);
  for (int i = 0; i < size(); ++i) {
    finish_reset_one(i);
    rewards_[static_cast<size_t>(i)] = 0.0f;
    terminated_[static_cast<size_t>(i)] = 0;
    truncated_[static_cast<size_t>(i)] = 0;
  }
}

void VectorEnv::step(const std::vector<int64_t>& actions) {
  const int n_agents = spec().n_agents;
  size_t expected = static_cast<size_t>(size() * n_agents);
  if (actions.size() != expected)
    throw InvalidActionError(
        fmt::format("{} actions were given for {} envs of {} agents each; expected {}.",
                    actions.size(), size(), n_agents, expected));
  // Every running copy's step is begun before any is finished (see Env::begin_step).
  for (int i = 0; i < size(); ++i)
    if (running_[static_cast<size_t>(i)])
      envs_[static_cast<size_t>(i)]->begin_step(actions.data() + i * n_agents);
  to_reset_.clear();
  for (int i = 0; i < size(); ++i) {
    auto idx = static_cast<size_t>(i);
    if (!running_[idx]) {
      rewards_[idx] = 0.0f;
      continue;
    }
    StepResult r = envs_[idx]->finish_step();
    EpisodeStats& stats = current_[idx];
    stats.episode_return += r.reward;
    stats.length += 1;
    rewards_[idx] = r.reward;
    terminated_[idx] = r.terminated;
    truncated_[idx] = r.truncated;
    if (r.terminated || r.truncated) {
      stats.won = r.won;
      stats.truncated = r.truncated;
      finished_.push_back(stats);
      if (options_.auto_reset) {
        to_reset_.push_back(i);
        continue;
      }
      running_[idx] = 0;
    }
    read_buffers(i);
  }
  for (int i : to_reset_) begin_reset_one(i);
  for (int i : to_reset_) finish_reset_one(i);
}

bool VectorEnv::any_running() const {
  return std::any_of(running_.begin(), running_.end(), [](uint8_t r) { return r != 0; });
}

std::vector<EpisodeStats> VectorEnv::take_finished() {
  std::vector<EpisodeStats> out;
  out.swap(finished_);
  return out;
}

void VectorEnv::set_episode_counters(std::vector<int64_t> counters) {
  if (counters.size() != envs_.size())
    throw CheckpointError(
        fmt::format("the checkpoint holds episode counters for {} envs, the run has {}.",
                    counters.size(), envs_.size()));
  episode_counters_ = std::move(counters);
}

}  // namespace utopia::envs
