// Env-only throughput: N copies stepped in lockstep under a uniform policy over the
// available actions, on the calling thread.
#pragma once

#include <cstdint>

#include "envs/env.h"

namespace utopia::envs {

struct EnvBenchmarkOptions {
  int num_envs = 1;
  int64_t steps = 1000000;  // env steps in all, summed over copies
  bool read_obs = true;     // also write observations and state every step
  uint64_t seed = 0;
};

struct EnvBenchmarkResult {
  int64_t env_steps = 0;
  int64_t agent_steps = 0;
  int64_t episodes = 0;
  double seconds = 0;
  double env_steps_per_s = 0;
  double agent_steps_per_s = 0;
};

EnvBenchmarkResult benchmark_env(const EnvMaker& make_env, const EnvBenchmarkOptions& options);

}  // namespace utopia::envs
