#include "envs/env_benchmark.h"

#include <algorithm>
#include <chrono>
#include <memory>
#include <vector>

#include "utopia/core/rng.h"

namespace utopia::envs {

EnvBenchmarkResult benchmark_env(const EnvMaker& make_env, const EnvBenchmarkOptions& o) {
  std::vector<std::unique_ptr<Env>> envs;
  for (int i = 0; i < o.num_envs; ++i) envs.push_back(make_env());
  const EnvSpec& s = envs.front()->spec();
  const size_t n = static_cast<size_t>(s.n_agents), a = static_cast<size_t>(s.n_actions);
  std::vector<uint8_t> avail(n * a);
  std::vector<float> obs(n * static_cast<size_t>(s.obs_dim)),
      state(static_cast<size_t>(s.state_dim));
  std::vector<int64_t> actions(n * static_cast<size_t>(o.num_envs));
  std::vector<int64_t> episode_of(static_cast<size_t>(o.num_envs), 0);
  uint64_t rng = splitmix64(o.seed);  // a cheap generator: the policy must not dominate
  for (int i = 0; i < o.num_envs; ++i)
    envs[static_cast<size_t>(i)]->begin_reset(derive_seed(o.seed, i, 0));
  for (auto& env : envs) env->finish_reset();

  EnvBenchmarkResult r;
  std::vector<int> ended;
  auto start = std::chrono::steady_clock::now();
  while (r.env_steps < o.steps) {
    // Split phases, as VectorEnv steps: external children work concurrently.
    const int stepping = static_cast<int>(std::min<int64_t>(o.num_envs, o.steps - r.env_steps));
    for (int i = 0; i < stepping; ++i) {
      Env& env = *envs[static_cast<size_t>(i)];
      env.write_avail_actions(avail.data());
      if (o.read_obs) {
        env.write_obs(obs.data());
        env.write_state(state.data());
      }
      int64_t* chosen = actions.data() + static_cast<size_t>(i) * n;
      for (size_t k = 0; k < n; ++k) {
        const uint8_t* row = avail.data() + k * a;
        int count = 0;
        for (size_t j = 0; j < a; ++j) count += row[j];
        rng = splitmix64(rng);
        int pick = static_cast<int>(rng % static_cast<uint64_t>(count > 0 ? count : 1));
        int64_t choice = 0;
        for (size_t j = 0; j < a; ++j)
          if (row[j] && pick-- == 0) {
            choice = static_cast<int64_t>(j);
            break;
          }
        chosen[k] = choice;
      }
      env.begin_step(chosen);
    }
    ended.clear();
    for (int i = 0; i < stepping; ++i) {
      StepResult sr = envs[static_cast<size_t>(i)]->finish_step();
      ++r.env_steps;
      if (sr.terminated || sr.truncated) {
        ++r.episodes;
        ended.push_back(i);
      }
    }
    for (int i : ended)
      envs[static_cast<size_t>(i)]->begin_reset(
          derive_seed(o.seed, i, ++episode_of[static_cast<size_t>(i)]));
    for (int i : ended) envs[static_cast<size_t>(i)]->finish_reset();
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  r.agent_steps = r.env_steps * s.n_agents;
  r.env_steps_per_s = r.env_steps / r.seconds;
  r.agent_steps_per_s = r.agent_steps / r.seconds;
  return r;
}

}  // namespace utopia::envs
