#include "utopia/runner/trainer.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <utility>

#include <fmt/format.h>
#include <torch/torch.h>

#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"
#include "utopia/core/log.h"
#include "utopia/core/metrics.h"
#include "utopia/core/progress.h"
#include "utopia/core/rng.h"
#include "utopia/core/stop_signal.h"
#include "utopia/distributed/group.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/compute_info.h"
#include "utopia/runner/episode_runner.h"
#include "utopia/runner/evaluate.h"
#include "utopia/runner/load_run.h"
#include "utopia/runner/run_dir.h"

namespace utopia::runner {

namespace fs = std::filesystem;
using nlohmann::json;

std::vector<std::string> metric_columns(const std::vector<std::string>& algorithm_metrics,
                                        bool reports_win) {
  std::vector<std::string> columns = {"env_steps",
                                      "episodes",
                                      "updates",
                                      "wall_seconds",
                                      "charts/SPS",
                                      "charts/episodic_return",
                                      "charts/episodic_length"};
  if (reports_win) columns.push_back("charts/win_rate");
  columns.insert(columns.end(), algorithm_metrics.begin(), algorithm_metrics.end());
  for (const char* c : {"eval/return_mean", "eval/return_std", "eval/win_rate",
                        "eval/end_step_mean", "eval/length_mean"})
    columns.emplace_back(c);
  return columns;
}

Trainer::Trainer(const Experiment& x, std::string run_dir, TrainerOptions options)
    : x_(x),
      run_dir_(std::move(run_dir)),
      checkpoint_dir_((fs::path(run_dir_) / "checkpoints").string()),
      options_(std::move(options)),
      started_(std::chrono::steady_clock::now()),
      group_(options_.group) {
  const int rank = group_ ? group_->rank() : 0, world = group_ ? group_->size() : 1;
  if (x.train.num_envs % world != 0)
    throw UserError(fmt::format(
        "train.num_envs is {}, which {} ranks cannot share: it must be a multiple of the ranks.",
        x.train.num_envs, world));
  if (group_) check_ranks_agree();
  if (leader()) lock_ = std::make_unique<RunDirLock>(run_dir_);
  fs::create_directories(checkpoint_dir_);
  if (!options_.resume && leader())
    write_json_file((fs::path(run_dir_) / "config.json").string(), x.config);

  torch::set_num_threads(x.train.threads);
  // The same initial parameters on every rank (join() also takes rank 0's); each rank's
  // own randomness (acting, replay sampling) from a stream of its rank, rank 0 keeping
  // the one-process stream.
  torch::manual_seed(derive_seed(x.train.seed, stream_id("torch")));
  spec_ = x.make_env()->spec();
  const uint64_t algorithm_seed = derive_seed(x.train.seed, stream_id("algorithm"));
  algorithm_ = x.make_algorithm(
      spec_, rank == 0 ? algorithm_seed : derive_seed(algorithm_seed, static_cast<uint64_t>(rank)));
  if (group_) algorithm_->join(*group_);
  // A stop need not wait for the rest of a batch's updates (seconds on larger maps). Data
  // parallel ranks would have to agree on the update to stop at, so there they do wait.
  if (!group_) algorithm_->set_interrupt([this] { return stop_asked_here(); });
  const int envs_per_rank = x.train.num_envs / world;
  runner_ = std::make_unique<EpisodeRunner>(x.make_env, envs_per_rank,
                                            derive_seed(x.train.seed, stream_id("train")),
                                            rank * envs_per_rank);
  st_.eval.next = x.eval.interval;
  st_.log.next = x.log.interval;
  st_.checkpoint.next = x.checkpoint.interval;
  if (options_.resume && options_.fork)
    throw std::logic_error("TrainerOptions: resume and fork are exclusive");
  if (options_.fork) {
    if (group_) throw std::logic_error("TrainerOptions: a fork runs in one process");
    resumed_from_ = options_.fork->checkpoint;
    st_ = load_checkpoint(resumed_from_, options_.fork->config, *algorithm_);
    if (st_.world_size != 1)
      throw CheckpointError(fmt::format(
          "checkpoint \"{}\" was written by a run on {} ranks: a fork runs in one process, "
          "from a one-process run's checkpoint.",
          resumed_from_, st_.world_size));
    runner_->vector_env().set_episode_counters(st_.episode_counters);
    // The fork's own intervals: with them unchanged, these are the clocks the checkpoint holds.
    for (auto [clock, interval] :
         {std::pair{&st_.eval, x.eval.interval}, std::pair{&st_.log, x.log.interval},
          std::pair{&st_.checkpoint, x.checkpoint.interval}}) {
      clock->next = interval;
      clock->advance(interval, st_.env_steps);
    }
    // An open row's scalars the fork's algorithm no longer logs would not fit its columns.
    const std::vector<std::string> names = algorithm_->metric_names();
    for (auto it = st_.open_row.algo.begin(); it != st_.open_row.algo.end();)
      it = std::find(names.begin(), names.end(), it->first) == names.end()
               ? st_.open_row.algo.erase(it)
               : std::next(it);
  }
  if (options_.resume) {
    auto checkpoints = list_checkpoints(checkpoint_dir_);
    // Stopped before its first checkpoint (or its env failed at the handshake): the run
    // starts again from its beginning, in place.
    started_over_ = checkpoints.empty();
    if (!started_over_) {
      resumed_from_ = checkpoints.back().path;
      const std::string mine =
          rank == 0 ? resumed_from_ : checkpoint_shard_path(resumed_from_, rank);
      st_ = load_checkpoint(mine, x.config, *algorithm_);
      if (st_.world_size != world)
        throw CheckpointError(fmt::format(
            "checkpoint \"{}\" was written by a run on {} rank(s); resume it on as many "
            "(utopia resume {} --nproc {}), not on {}.",
            resumed_from_, st_.world_size, run_dir_, st_.world_size, world));
      runner_->vector_env().set_episode_counters(st_.episode_counters);
      saved_at_ = st_.env_steps;
      // The next checkpoint by this config's interval (a resume may change it; with the
      // interval unchanged this is the step the checkpoint holds).
      st_.checkpoint.next = x.checkpoint.interval;
      st_.checkpoint.advance(x.checkpoint.interval, st_.env_steps);
    }
    if (options_.rewrite_config && leader())
      write_json_file((fs::path(run_dir_) / "config.json").string(), x.config);
  }
  st_.world_size = world;
  open_outputs();
}

bool Trainer::leader() const { return !group_ || group_->rank() == 0; }

void Trainer::check_ranks_agree() {
  // Every rank must run the same experiment, start or resume alike, in the same place.
  const json mine = {{"config", x_.config}, {"resume", options_.resume}, {"run_dir", run_dir_}};
  const std::vector<std::string> all = group_->allgather(mine.dump());
  const json first = json::parse(all[0]);
  for (int r = 1; r < group_->size(); ++r) {
    const json theirs = json::parse(all[static_cast<size_t>(r)]);
    if (theirs == first) continue;
    std::string what =
        theirs["config"] != first["config"]
            ? "its config differs at " + first_differing_key(first["config"], theirs["config"])
        : theirs["resume"] != first["resume"] ? "one resumes, one starts"
                                              : "its run directory differs";
    throw UserError(fmt::format(
        "rank {} does not run what rank 0 runs: {}. Start every rank with the same experiment "
        "file, overrides and run directory.",
        r, what));
  }
}

void Trainer::check_same_parameters() {
  const std::vector<std::string> all =
      group_->allgather(std::to_string(parameter_digest(algorithm_->parameter_snapshot())));
  for (int r = 1; r < group_->size(); ++r)
    if (all[static_cast<size_t>(r)] != all[0])
      throw distributed::DistributedError(fmt::format(
          "the ranks' parameters diverged: rank {}'s differ from rank 0's after {} updates (a "
          "nondeterministic or unsynchronised update); the run stops, its last checkpoint stays.",
          r, st_.updates));
  checked_at_updates_ = st_.updates;
}

bool Trainer::stop_asked_here() const {
  return stop_requested() || (options_.stop_when && options_.stop_when(st_.env_steps));
}

bool Trainer::stop_now() {
  const bool mine = stop_asked_here();
  if (!group_) return mine;
  return group_->max(mine ? 1 : 0) > 0;
}

void Trainer::open_outputs() {
  const Experiment& x = x_;
  const bool quiet = options_.quiet || !leader();
  if (leader())
    metrics_ = std::make_unique<MetricsWriter>(
        run_dir_, metric_columns(algorithm_->metric_names(), spec_.reports_win),
        (options_.resume && !started_over_) || options_.fork ? st_.metrics_rows : 0);
  ProgressOptions progress_options;
  progress_options.label = x.name;
  progress_options.total_steps = x.train.env_steps;
  progress_options.total_episodes = x.train.episodes;
  progress_options.force_plain = x.log.progress == "plain";
  progress_options.silent = quiet || x.log.progress == "off";
  progress_ = std::make_unique<ProgressLine>(progress_options);
  // Ranks after the first log to log.rank<R>.txt, without echo (their errors reach stderr).
  const std::string log_name = leader() ? "log.txt" : fmt::format("log.rank{}.txt", group_->rank());
  log_ = std::make_unique<RunLog>((fs::path(run_dir_) / log_name).string(), !quiet);
  if (leader())
    evaluator_ = std::make_unique<Evaluator>(x.make_env, x.eval.episodes, eval_seed(x.train.seed));
  steps_at_start_ = st_.env_steps;
  updates_at_start_ = st_.updates;
  wall_before_ = st_.wall_seconds;
}

Trainer::~Trainer() = default;

void Trainer::note(const std::string& message) {
  progress_->clear();
  log_->info(message);
}

void Trainer::log_only(const std::string& message) {
  log_->set_echo(false);
  log_->info(message);
  log_->set_echo(!options_.quiet && leader());
}

double Trainer::seconds_here() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - started_).count();
}

double Trainer::sps_here() const {
  const double s = seconds_here();
  return s > 0 ? static_cast<double>(st_.env_steps - steps_at_start_) / s : 0.0;
}

bool Trainer::budget_spent() const {
  return st_.env_steps >= x_.train.env_steps ||
         (x_.train.episodes > 0 && st_.episodes >= x_.train.episodes);
}

void Trainer::save() {
  st_.wall_seconds = wall_before_ + seconds_here();
  st_.episode_counters = runner_->vector_env().episode_counters();
  std::string path = checkpoint_path(checkpoint_dir_, st_.env_steps);
  if (group_) {
    // Whole or absent: every other rank's shard is on disk before rank 0's file, the one
    // a resume looks for, is written (each file atomically).
    if (!leader())
      save_checkpoint(checkpoint_shard_path(path, group_->rank()), x_.config, st_, *algorithm_);
    group_->barrier();
  }
  if (leader()) {
    save_checkpoint(path, x_.config, st_, *algorithm_);
    prune_checkpoints(checkpoint_dir_, x_.checkpoint.keep, x_.checkpoint.keep_steps);
  }
  log_only(fmt::format("checkpoint {}", path));
  saved_at_ = st_.env_steps;
}

void Trainer::evaluate(MetricRow& row) {
  if (!leader()) {  // rank 0 evaluates; the others wait for it at the next collective
    st_.eval.advance(x_.eval.interval, st_.env_steps);
    return;
  }
  EvalResult ev = evaluator_->evaluate(*algorithm_);
  EvalRecord record;
  record.env_steps = st_.env_steps;
  record.episodes = ev.episodes;
  record.return_mean = ev.return_mean;
  record.return_std = ev.return_std;
  record.win_rate = ev.win_rate;
  record.end_step_mean = ev.end_step_mean;
  st_.last_eval = record;
  if (!st_.best_eval || ev.return_mean > st_.best_eval->return_mean)
    st_.best_eval = BestEval{ev.return_mean, st_.env_steps};
  row["eval/return_mean"] = ev.return_mean;
  row["eval/return_std"] = ev.return_std;
  if (ev.win_rate) row["eval/win_rate"] = *ev.win_rate;
  if (ev.end_step_mean) row["eval/end_step_mean"] = *ev.end_step_mean;
  // With the win rate it tells a lost fight (short episodes) from a stalled one (the limit).
  row["eval/length_mean"] = ev.length_mean;
  st_.eval.advance(x_.eval.interval, st_.env_steps);
  log_only(fmt::format("eval at {} env steps: {}", st_.env_steps, record.describe()));
}

void Trainer::write_row(MetricRow& row) {
  if (group_) {  // the row covers every rank's episodes and updates
    const std::vector<std::string> all = group_->allgather(st_.open_row.to_json().dump());
    OpenRow merged;
    for (const std::string& r : all) merged.merge(OpenRow::from_json(json::parse(r)));
    st_.open_row = merged;
  }
  if (!leader()) {
    st_.open_row = OpenRow{};
    st_.log.advance(x_.log.interval, st_.env_steps);
    return;
  }
  const OpenRow& open = st_.open_row;
  row["env_steps"] = static_cast<double>(st_.env_steps);
  row["episodes"] = static_cast<double>(st_.episodes);
  row["updates"] = static_cast<double>(st_.updates);
  row["wall_seconds"] = wall_before_ + seconds_here();
  row["charts/SPS"] = sps_here();
  if (open.episodes > 0) {
    row["charts/episodic_return"] = open.return_sum / open.episodes;
    row["charts/episodic_length"] = open.length_sum / open.episodes;
    if (spec_.reports_win) row["charts/win_rate"] = open.wins / open.episodes;
  }
  for (const auto& [name, sc] : open.algo) row[name] = sc.first / sc.second;
  metrics_->write(row);
  st_.metrics_rows = metrics_->rows_written();
  st_.open_row = OpenRow{};
  st_.log.advance(x_.log.interval, st_.env_steps);
}

void Trainer::after_batch(bool last) {
  MetricRow row;
  bool write = last || st_.log.due(st_.env_steps);
  if (last || st_.eval.due(st_.env_steps)) {
    evaluate(row);
    write = true;
  }
  if (write) write_row(row);
  if (last || st_.checkpoint.due(st_.env_steps)) {
    // Advance first: the checkpoint holds the next due step, so a resumed run does not
    // write another checkpoint after its first batch.
    st_.checkpoint.advance(x_.checkpoint.interval, st_.env_steps);
    save();
  }
}

void Trainer::collect_and_train() {
  data::EpisodeBatch batch;
  BatchResult result = runner_->run(*algorithm_, st_.env_steps, /*explore=*/true, &batch);
  int64_t steps = result.env_steps, episodes = static_cast<int64_t>(result.episodes.size());
  if (group_) {  // the run's clocks count every rank's steps
    std::vector<torch::Tensor> counts = {torch::tensor({steps, episodes}, torch::kInt64)};
    group_->allreduce_sum(counts);
    steps = counts[0][0].item<int64_t>();
    episodes = counts[0][1].item<int64_t>();
  }
  st_.env_steps += steps;
  st_.episodes += episodes;
  for (const auto& e : result.episodes) st_.open_row.add_episode(e);
  algorithm_->observe(batch);
  train_algorithm();
}

void Trainer::train_algorithm() {
  for (const MetricRow& update : algorithm_->train(st_.env_steps, st_.episodes)) {
    for (const auto& [name, value] : update)
      if (name.find("loss") != std::string::npos && !std::isfinite(value))
        throw std::runtime_error(fmt::format(
            "{} is {} at {} env steps (update {}); the training diverged, so the run stops "
            "without saving: its last checkpoint is the last good state.",
            name, value, st_.env_steps, st_.updates + 1));
    st_.open_row.add_update(update);
    ++st_.updates;
  }
  if (group_ && options_.check_every > 0 &&
      st_.updates - checked_at_updates_ >= options_.check_every)
    check_same_parameters();
}

TrainResult Trainer::run() {
  if (started_over_)
    note(fmt::format("{} has no checkpoint yet: starting it from the beginning", run_dir_));
  else if (options_.resume)
    note(fmt::format("resuming {} at {} env steps from {}", x_.name, st_.env_steps, resumed_from_));
  else if (options_.fork)
    note(fmt::format("forking {} at {} env steps from {} (budget {} env steps) in {}", x_.name,
                     st_.env_steps, resumed_from_, x_.train.env_steps, run_dir_));
  else
    note(fmt::format("starting {} ({} on {}, seed {}, {} envs, budget {} env steps) in {}", x_.name,
                     x_.algo_name, x_.env_name, x_.train.seed, x_.train.num_envs,
                     x_.train.env_steps, run_dir_));
  log_only(fmt::format("compute: {}", describe_compute()));
  try {
    return run_loop();
  } catch (const Interrupted& e) {
    // A wait on an external env cut short: the state in memory is mid-batch and cannot
    // be saved, so the run continues from its last checkpoint, as it would after a kill.
    std::string where =
        saved_at_ >= 0
            ? fmt::format("resume continues from its checkpoint at {} env steps", saved_at_)
            : "it has no checkpoint yet, so resume starts it from the beginning";
    std::string message =
        fmt::format("{} Nothing after the last checkpoint was saved: {}.", e.what(), where);
    try {
      progress_->clear();
      log_only("stopped by a signal: " + message);
    } catch (...) {
    }
    throw Interrupted(message);
  } catch (const std::exception& e) {
    try {  // into log.txt while that is still possible (not on a full disk)
      progress_->clear();
      log_only(fmt::format("stopped by an error: {}", e.what()));
    } catch (...) {
    }
    throw;
  }
}

TrainResult Trainer::run_loop() {
  bool stopped = false;
  if (options_.fork) save();  // the loaded state as this run's first checkpoint
  const auto batch_done = [&] {
    after_batch(budget_spent());
    progress_->update(st_.env_steps, st_.episodes, sps_here(),
                      st_.last_eval ? st_.last_eval->describe() : "");
  };
  if (algorithm_->updates_pending()) {  // stopped in the middle of the last batch's updates
    train_algorithm();
    stopped = algorithm_->updates_pending();
    if (!stopped) batch_done();
  }
  while (!stopped && !budget_spent()) {
    if (stop_now()) {
      stopped = true;
      break;
    }
    collect_and_train();
    // Interrupted by a stop: the batch's other updates come first after a resume.
    stopped = algorithm_->updates_pending();
    if (!stopped) batch_done();
  }
  // A budget of 0 env steps: evaluation only (scripted policies, untrained baselines).
  // Rank 0 alone holds the evaluations, so it decides for every rank.
  bool never_evaluated = !st_.last_eval;
  if (group_) never_evaluated = group_->max(leader() && never_evaluated ? 1 : 0) > 0;
  if (!stopped && never_evaluated) after_batch(true);
  if (stopped && (saved_at_ != st_.env_steps || algorithm_->updates_pending())) save();
  progress_->finish();

  TrainResult result;
  // Stopped inside the last batch's updates: the budget is spent, the run is not done.
  result.finished = budget_spent() && !algorithm_->updates_pending();
  result.summary = summary(result.finished);
  if (leader()) write_json_file((fs::path(run_dir_) / "summary.json").string(), result.summary);
  if (stopped) {
    mark_stop_in_good_order();  // a second signal from here on exits as a clean stop
    if (algorithm_->updates_pending())
      log_only(
          "stopped in the middle of the last batch's updates: a resume makes the rest "
          "first");
    note(fmt::format("stopped at {} env steps; resume with: utopia resume {}", st_.env_steps,
                     run_dir_));
  } else
    note(fmt::format("finished {} env steps in {}", st_.env_steps,
                     format_duration(result.summary["wall_seconds"].get<double>())));
  return result;
}

json Trainer::summary(bool finished) const {
  const double wall = wall_before_ + seconds_here();
  const std::optional<EvalRecord>& ev = st_.last_eval;
  auto or_null = [](const std::optional<double>& v) { return v ? json(*v) : json(nullptr); };
  json j = {
      {"name", x_.name},
      {"env", x_.env_name},
      {"algo", x_.algo_name},
      {"seed", x_.train.seed},
      {"num_envs", x_.train.num_envs},
      {"finished", finished},
      {"env_steps", st_.env_steps},
      {"episodes", st_.episodes},
      {"updates", st_.updates},
      {"wall_seconds", wall},
      {"sps", wall > 0 ? static_cast<double>(st_.env_steps) / wall : 0.0},
      {"eval_episodes", x_.eval.episodes},
      {"eval_env_steps", ev ? json(ev->env_steps) : json(nullptr)},
      {"eval_return_mean", ev ? json(ev->return_mean) : json(nullptr)},
      {"eval_return_std", ev ? json(ev->return_std) : json(nullptr)},
      {"eval_win_rate", ev ? or_null(ev->win_rate) : json(nullptr)},
      {"eval_end_step_mean", ev ? or_null(ev->end_step_mean) : json(nullptr)},
      {"optimal_end_step",
       spec_.optimal_end_step > 0 ? json(spec_.optimal_end_step) : json(nullptr)},
      {"best_eval_return", st_.best_eval ? json(st_.best_eval->return_mean) : json(nullptr)},
      {"best_eval_first_env_steps", st_.best_eval ? json(st_.best_eval->env_steps) : json(nullptr)},
  };
  if (group_) {
    // Rank 0's time in collectives since this process started (its share of the run's cost).
    auto stats = [](const distributed::CollectiveStats& c) {
      return json{{"calls", c.calls}, {"bytes", c.bytes}, {"seconds", c.seconds}};
    };
    j["distributed"] = {{"ranks", group_->size()},
                        {"seconds_here", seconds_here()},
                        {"updates_here", st_.updates - updates_at_start_},
                        {"collectives", stats(group_->all_stats())},
                        {"gradient_allreduce", stats(group_->gradient_stats())}};
  }
  return j;
}

TrainResult train(const Experiment& experiment, const std::string& run_dir,
                  const TrainerOptions& options) {
  return Trainer(experiment, run_dir, options).run();
}

}  // namespace utopia::runner
