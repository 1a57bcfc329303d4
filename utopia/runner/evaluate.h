// Greedy evaluation of an algorithm's policy over a fixed set of episodes.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "envs/env.h"
#include "utopia/algos/algorithm.h"

namespace utopia::runner {

class EpisodeRunner;

// One evaluation episode as played, kept with Evaluator::keep_episodes (`utopia eval
// --actions`): what a summary's win rate hides, e.g. a greedy agent stepping back and forth.
struct EvalEpisode {
  int64_t length = 0;
  bool won = false;
  double episode_return = 0.0;
  std::vector<int64_t> actions;  // [length, N]: step t's joint action at t * N
};

struct EvalResult {
  int episodes = 0;
  double return_mean = 0.0;
  double return_std = 0.0;
  std::optional<double> win_rate;       // envs that report wins
  std::optional<double> end_step_mean;  // envs whose metric is the end step
  double length_mean = 0.0;
  std::vector<EvalEpisode> played;  // every episode, in order, with keep_episodes only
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
  // Keep every episode's joint actions in EvalResult::played (off: summaries only).
  Evaluator& keep_episodes(bool keep) {
    keep_episodes_ = keep;
    return *this;
  }

 private:
  envs::EnvMaker make_env_;
  int episodes_;
  uint64_t seed_;
  bool interruptible_;
  bool keep_episodes_ = false;
  std::unique_ptr<EpisodeRunner> runner_;  // built at the first evaluation
};

// Kept episodes as CSV, one row per agent per step: episode, won (0/1), length, return,
// step, agent, action.
std::string played_episodes_csv(const std::vector<EvalEpisode>& played, int64_t n_agents);

// The seed of a run's evaluation episodes.
uint64_t eval_seed(uint64_t run_seed);

}  // namespace utopia::runner
