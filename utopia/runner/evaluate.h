// Greedy evaluation of an algorithm's policy over a fixed set of episodes.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>

#include "envs/env.h"
#include "utopia/algos/algorithm.h"

namespace utopia::runner {

class EpisodeRunner;

struct EvalResult {
  int episodes = 0;
  double return_mean = 0.0;
  double return_std = 0.0;
  std::optional<double> win_rate;       // envs that report wins
  std::optional<double> end_step_mean;  // envs whose metric is the end step
  double length_mean = 0.0;
};

// Episode k of evaluation copy i uses derive_seed(seed, i, k): every evaluation of a
// run sees the same episodes, so evaluations are comparable across a run. A stop signal
// (SIGINT/SIGTERM) ends it between batches of episodes with Interrupted.
EvalResult evaluate(algos::Algorithm& algorithm, const envs::EnvMaker& make_env, int episodes,
                    uint64_t seed);

// The same, keeping its env copies from one evaluation to the next (an external env's
// child processes start once per run, not once per evaluation).
class Evaluator {
 public:
  // interruptible: a stop signal throws Interrupted between batches (`utopia eval`);
  // training evaluates to the end and stops at its next batch boundary instead.
  Evaluator(envs::EnvMaker make_env, int episodes, uint64_t seed, bool interruptible = false);
  ~Evaluator();
  EvalResult evaluate(algos::Algorithm& algorithm);

 private:
  envs::EnvMaker make_env_;
  int episodes_;
  uint64_t seed_;
  bool interruptible_;
  std::unique_ptr<EpisodeRunner> runner_;  // built at the first evaluation
};

// The seed of a run's evaluation episodes.
uint64_t eval_seed(uint64_t run_seed);

}  // namespace utopia::runner
