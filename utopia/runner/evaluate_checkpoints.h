// A saved run's learning curve under other acting settings: greedy evaluation of every
// checkpoint it kept (`utopia eval --checkpoint all`), e.g. live against averaged weights.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "utopia/runner/evaluate.h"

namespace utopia::runner {

struct CheckpointEvaluation {
  int64_t env_steps = 0;
  std::string checkpoint;  // the file
  EvalResult result;
};

// Every checkpoint in `run_dir`/checkpoints, oldest first, each evaluated as `utopia eval
// --checkpoint FILE` evaluates it (the run's evaluation episodes; `episodes`, else the
// config's eval.episodes). `after_each` sees the rows so far after every checkpoint, so a
// caller that writes them loses none to a stop signal. Throws CheckpointError when the run
// has no checkpoint, and what load_run and evaluate throw.
std::vector<CheckpointEvaluation> evaluate_every_checkpoint(
    const std::string& run_dir, std::optional<int> episodes,
    const std::vector<std::string>& acting_overrides,
    const std::function<void(const std::vector<CheckpointEvaluation>&)>& after_each = {});

// The rows as CSV: env_steps, checkpoint, episodes, return_mean, return_std, win_rate,
// end_step_mean, length_mean (an empty field where the env reports no win or end step).
std::string checkpoint_evaluations_csv(const std::vector<CheckpointEvaluation>& rows);

}  // namespace utopia::runner
