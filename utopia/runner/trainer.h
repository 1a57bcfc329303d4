// The training loop: collect a batch of episodes, store it, train, then evaluate, log
// and checkpoint as their clocks fall due; until the budget is spent or a stop is
// requested.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "utopia/runner/experiment.h"
#include "utopia/runner/run_dir.h"
#include "utopia/runner/trainer_state.h"

namespace utopia::distributed {
class Group;
}

namespace utopia {
class MetricsWriter;
class ProgressLine;
class RunLog;
}  // namespace utopia

namespace utopia::runner {

class EpisodeRunner;
class Evaluator;

// Where a fork (`utopia fork`) starts: another run's checkpoint, and the config that run
// was trained with (the checkpoint is checked against it, not against the fork's).
struct ForkSource {
  std::string checkpoint;
  nlohmann::json config;
};

struct TrainerOptions {
  bool resume = false;  // continue from the latest checkpoint in the run directory
  // Start from another run's checkpoint instead of from scratch (not with resume). The run
  // directory holds that run's metrics files, cut here to the checkpoint's rows; the first
  // thing the run does is save the loaded state as its own checkpoint, under its config, so
  // `utopia resume` continues it like any run.
  std::optional<ForkSource> fork;
  bool quiet = false;   // no progress line and no log echo on stderr
  // Resume with changed budgets: config.json is rewritten with the experiment's config
  // once its checkpoint has loaded (a refused resume changes nothing on disk).
  bool rewrite_config = false;
  // Stops (with a checkpoint, as a signal would) once this returns true for the current
  // env step count: before a batch, or between a batch's updates where the algorithm
  // allows (Algorithm::set_interrupt). For tests of interruption and resume.
  std::function<bool(int64_t env_steps)> stop_when;
  // Data parallel over this group's ranks (null: one process). Rank r steps env copies
  // r * E/W .. (r+1) * E/W - 1 of the run's E (train.num_envs must divide by W) and
  // trains on its own replay with gradients averaged over the group. Rank 0 alone
  // evaluates and writes the metrics, log, summary and config; every rank writes its
  // checkpoint shard, rank 0 last.
  std::shared_ptr<distributed::Group> group;
  // Data parallel: every this many updates, the ranks compare a digest of their
  // parameters and stop with an error if they differ (0: never).
  int64_t check_every = 100;
};

struct TrainResult {
  bool finished = false;   // the budget was reached (false: stopped, resumable)
  nlohmann::json summary;  // as written to summary.json
};

// One run (or its continuation) in a run directory holding config.json, metrics.jsonl,
// metrics.csv, log.txt, checkpoints/ and summary.json.
class Trainer {
 public:
  Trainer(const Experiment& experiment, std::string run_dir, TrainerOptions options = {});
  ~Trainer();
  TrainResult run();

 private:
  void open_outputs();  // metrics, progress line, log, evaluator
  TrainResult run_loop();
  void collect_and_train();
  // algorithm_->train() at the current clocks, its updates into the open row.
  void train_algorithm();
  // After each batch (and once at the end): evaluate, write a row, checkpoint, as due.
  void after_batch(bool last);
  void evaluate(MetricRow& row);
  void write_row(MetricRow& row);
  void save();
  bool budget_spent() const;
  bool stop_asked_here() const;  // a signal or stop_when, in this process
  bool stop_now();               // stop_asked_here(), agreed by every rank
  bool leader() const;           // writes the run's files (rank 0, or the one process)
  void check_ranks_agree();      // same config (at start) on every rank
  void check_same_parameters();
  double seconds_here() const;
  double sps_here() const;
  nlohmann::json summary(bool finished) const;
  void note(const std::string& message);      // log.txt and stderr
  void log_only(const std::string& message);  // log.txt

  const Experiment& x_;
  const std::string run_dir_, checkpoint_dir_;
  const TrainerOptions options_;
  const std::chrono::steady_clock::time_point started_;
  std::shared_ptr<distributed::Group> group_;
  std::unique_ptr<RunDirLock> lock_;  // rank 0's, for its life: one writer per run directory
  envs::EnvSpec spec_;
  std::unique_ptr<algos::Algorithm> algorithm_;
  std::unique_ptr<EpisodeRunner> runner_;
  TrainerState st_;
  std::string resumed_from_;
  std::unique_ptr<MetricsWriter> metrics_;
  std::unique_ptr<ProgressLine> progress_;
  std::unique_ptr<RunLog> log_;
  std::unique_ptr<Evaluator> evaluator_;
  int64_t steps_at_start_ = 0, updates_at_start_ = 0;
  double wall_before_ = 0;
  int64_t saved_at_ = -1;
  bool started_over_ = false;  // resumed a run that never wrote a checkpoint: from step 0
  int64_t checked_at_updates_ = 0;
};

// Runs (or resumes) `experiment` in `run_dir`: Trainer(...).run().
TrainResult train(const Experiment& experiment, const std::string& run_dir,
                  const TrainerOptions& options = {});

// The metrics columns of a run, in file order.
std::vector<std::string> metric_columns(const std::vector<std::string>& algorithm_metrics,
                                        bool reports_win);

}  // namespace utopia::runner
