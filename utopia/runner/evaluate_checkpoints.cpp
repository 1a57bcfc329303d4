#include "utopia/runner/evaluate_checkpoints.h"

#include <filesystem>

#include <fmt/format.h>

#include "utopia/runner/load_run.h"
#include "utopia/runner/run_dir.h"

namespace utopia::runner {

std::vector<CheckpointEvaluation> evaluate_every_checkpoint(
    const std::string& run_dir, std::optional<int> episodes,
    const std::vector<std::string>& acting_overrides,
    const std::function<void(const std::vector<CheckpointEvaluation>&)>& after_each) {
  std::vector<CheckpointEvaluation> rows;
  for (const CheckpointEntry& entry : run_checkpoints(run_dir)) {
    // A fresh load per checkpoint: each row is exactly what `utopia eval --checkpoint` gives.
    LoadedRun run = load_run(run_dir, entry.path, acting_overrides);
    const Experiment& x = run.experiment;
    EvalResult r = evaluate(*run.algorithm, x.make_env, episodes.value_or(x.eval.episodes),
                            eval_seed(x.train.seed));
    rows.push_back({entry.env_steps, entry.path, r});
    if (after_each) after_each(rows);
  }
  return rows;
}

std::string checkpoint_evaluations_csv(const std::vector<CheckpointEvaluation>& rows) {
  auto optional_field = [](const std::optional<double>& v) {
    return v ? fmt::format("{}", *v) : std::string();
  };
  std::string csv =
      "env_steps,checkpoint,episodes,return_mean,return_std,win_rate,end_step_mean,length_mean\n";
  for (const auto& row : rows) {
    const EvalResult& r = row.result;
    csv += fmt::format("{},{},{},{},{},{},{},{}\n", row.env_steps,
                       std::filesystem::path(row.checkpoint).filename().string(), r.episodes,
                       r.return_mean, r.return_std, optional_field(r.win_rate),
                       optional_field(r.end_step_mean), r.length_mean);
  }
  return csv;
}

}  // namespace utopia::runner
