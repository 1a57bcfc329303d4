// Runs one episode in each of N envs side by side, acting with an algorithm, and
// records the episodes for replay (PyMARL's parallel runner, in one process).
#pragma once

#include <cstdint>
#include <vector>

#include "envs/vector_env.h"
#include "utopia/algos/algorithm.h"
#include "utopia/data/episode_batch.h"

namespace utopia::runner {

struct BatchResult {
  std::vector<envs::EpisodeStats> episodes;  // in env order
  int64_t env_steps = 0;
};

class EpisodeRunner {
 public:
  // Steps copies first_copy .. first_copy + num_envs - 1 (their seeding indices).
  EpisodeRunner(const envs::EnvMaker& make_env, int num_envs, uint64_t seed, int first_copy = 0);

  // One episode per env. `explore` picks the behaviour policy; `record`, when not
  // null, receives the episodes. `env_steps` is the schedule clock for exploration.
  BatchResult run(algos::Algorithm& algorithm, int64_t env_steps, bool explore,
                  data::EpisodeBatch* record);

  envs::VectorEnv& vector_env() { return envs_; }
  const envs::EnvSpec& spec() const { return envs_.spec(); }

 private:
  envs::VectorEnv envs_;
  std::vector<int64_t> actions_;
};

}  // namespace utopia::runner
