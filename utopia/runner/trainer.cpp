#include "utopia/runner/trainer.h"

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>

#include <fmt/format.h>
#include <torch/torch.h>

#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"
#include "utopia/core/log.h"
#include "utopia/core/metrics.h"
#include "utopia/core/progress.h"
#include "utopia/core/rng.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/episode_runner.h"
#include "utopia/runner/evaluate.h"
#include "utopia/runner/run_dir.h"
#include "utopia/runner/stop_signal.h"

namespace utopia::runner {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

// Sums of the metrics row being built; part of the checkpoint so resume is exact.
struct OpenRow {
  double return_sum = 0, length_sum = 0, wins = 0, episodes = 0;
  std::map<std::string, std::pair<double, double>> algo;  // name -> (sum, count)

  void add_episode(const envs::EpisodeStats& e) {
    return_sum += e.episode_return;
    length_sum += e.length;
    wins += e.won ? 1 : 0;
    episodes += 1;
  }
  void add_update(const MetricRow& row) {
    for (const auto& [name, value] : row) {
      auto& [sum, count] = algo[name];
      sum += value;
      count += 1;
    }
  }
  json to_json() const {
    json a = json::object();
    for (const auto& [name, sc] : algo) a[name] = {sc.first, sc.second};
    return {{"return_sum", return_sum},
            {"length_sum", length_sum},
            {"wins", wins},
            {"episodes", episodes},
            {"algo", a}};
  }
  static OpenRow from_json(const json& j) {
    OpenRow r;
    if (j.empty()) return r;
    r.return_sum = j.at("return_sum");
    r.length_sum = j.at("length_sum");
    r.wins = j.at("wins");
    r.episodes = j.at("episodes");
    for (auto it = j.at("algo").begin(); it != j.at("algo").end(); ++it)
      r.algo[it.key()] = {(*it)[0].get<double>(), (*it)[1].get<double>()};
    return r;
  }
};

json eval_to_json(const EvalResult& e, int64_t env_steps) {
  return {{"env_steps", env_steps},
          {"episodes", e.episodes},
          {"return_mean", e.return_mean},
          {"return_std", e.return_std},
          {"win_rate", e.win_rate ? json(*e.win_rate) : json(nullptr)},
          {"end_step_mean", e.end_step_mean ? json(*e.end_step_mean) : json(nullptr)}};
}

std::string describe_eval(const json& e) {
  if (e.is_null()) return "";
  std::string s = fmt::format("return {:.2f} ± {:.2f}", e["return_mean"].get<double>(),
                              e["return_std"].get<double>());
  if (!e["win_rate"].is_null()) s += fmt::format(", win rate {:.2f}", e["win_rate"].get<double>());
  if (!e["end_step_mean"].is_null())
    s += fmt::format(", end step {:.2f}", e["end_step_mean"].get<double>());
  return s;
}

void advance_past(int64_t& next, int64_t interval, int64_t now) {
  while (next <= now) next += interval;
}

}  // namespace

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
  for (const char* c :
       {"eval/return_mean", "eval/return_std", "eval/win_rate", "eval/end_step_mean"})
    columns.emplace_back(c);
  return columns;
}

TrainResult train(const Experiment& x, const std::string& run_dir, const TrainerOptions& options) {
  const auto started = std::chrono::steady_clock::now();
  const std::string checkpoint_dir = (fs::path(run_dir) / "checkpoints").string();
  fs::create_directories(checkpoint_dir);
  if (!options.resume) write_json_file((fs::path(run_dir) / "config.json").string(), x.config);

  torch::set_num_threads(x.train.threads);
  torch::manual_seed(derive_seed(x.train.seed, stream_id("torch")));
  const envs::EnvSpec spec = x.make_env()->spec();
  auto algorithm = x.make_algorithm(spec, derive_seed(x.train.seed, stream_id("algorithm")));
  EpisodeRunner runner(x.make_env, x.train.num_envs, derive_seed(x.train.seed, stream_id("train")));

  TrainerState st;
  st.next_eval = x.eval.interval;
  st.next_log = x.log.interval;
  st.next_checkpoint = x.checkpoint.interval;
  std::string resumed_from;
  if (options.resume) {
    auto checkpoints = list_checkpoints(checkpoint_dir);
    if (checkpoints.empty())
      throw CheckpointError(fmt::format(
          "run directory \"{}\" has no checkpoint to resume from; start it anew with utopia run.",
          run_dir));
    resumed_from = checkpoints.back().path;
    st = load_checkpoint(resumed_from, x.config, *algorithm);
    runner.vector_env().set_episode_counters(st.episode_counters);
  }

  MetricsWriter metrics(run_dir, metric_columns(algorithm->metric_names(), spec.reports_win),
                        options.resume ? st.metrics_rows : 0);
  ProgressOptions progress_options;
  progress_options.label = x.name;
  progress_options.total_steps = x.train.env_steps;
  progress_options.total_episodes = x.train.episodes;
  progress_options.force_plain = x.log.progress == "plain";
  progress_options.silent = options.quiet || x.log.progress == "off";
  ProgressLine progress(progress_options);
  RunLog log((fs::path(run_dir) / "log.txt").string(), !options.quiet);
  // Key events go to stderr too; evaluations and checkpoints only to log.txt (the
  // progress line shows the last evaluation).
  auto note = [&](const std::string& message) {
    progress.clear();
    log.info(message);
  };
  auto log_only = [&](const std::string& message) {
    log.set_echo(false);
    log.info(message);
    log.set_echo(!options.quiet);
  };
  if (options.resume)
    note(fmt::format("resuming {} at {} env steps from {}", x.name, st.env_steps, resumed_from));
  else
    note(fmt::format("starting {} ({} on {}, seed {}, {} envs, budget {} env steps) in {}", x.name,
                     x.algo_name, x.env_name, x.train.seed, x.train.num_envs, x.train.env_steps,
                     run_dir));

  const int64_t steps_at_start = st.env_steps;
  const double wall_before = st.wall_seconds;
  auto seconds_here = [&] {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
  };
  auto sps_here = [&] {
    double s = seconds_here();
    return s > 0 ? static_cast<double>(st.env_steps - steps_at_start) / s : 0.0;
  };
  auto save = [&] {
    st.wall_seconds = wall_before + seconds_here();
    st.episode_counters = runner.vector_env().episode_counters();
    std::string path = checkpoint_path(checkpoint_dir, st.env_steps);
    save_checkpoint(path, x.config, st, *algorithm);
    prune_checkpoints(checkpoint_dir, x.checkpoint.keep);
    log_only(fmt::format("checkpoint {}", path));
  };

  OpenRow row = OpenRow::from_json(st.open_row);
  int64_t saved_at = options.resume ? st.env_steps : -1;
  // After each batch (and once at the end): evaluate, write a row, checkpoint, as due.
  Evaluator evaluator(x.make_env, x.eval.episodes, eval_seed(x.train.seed));
  auto after_batch = [&](bool last) {
    MetricRow out;
    bool write_row = last || st.env_steps >= st.next_log;
    if (last || st.env_steps >= st.next_eval) {
      EvalResult ev = evaluator.evaluate(*algorithm);
      st.last_eval = eval_to_json(ev, st.env_steps);
      if (st.best_eval.is_null() || ev.return_mean > st.best_eval["return_mean"].get<double>())
        st.best_eval = {{"return_mean", ev.return_mean}, {"env_steps", st.env_steps}};
      out["eval/return_mean"] = ev.return_mean;
      out["eval/return_std"] = ev.return_std;
      if (ev.win_rate) out["eval/win_rate"] = *ev.win_rate;
      if (ev.end_step_mean) out["eval/end_step_mean"] = *ev.end_step_mean;
      advance_past(st.next_eval, x.eval.interval, st.env_steps);
      log_only(fmt::format("eval at {} env steps: {}", st.env_steps, describe_eval(st.last_eval)));
      write_row = true;
    }
    if (write_row) {
      out["env_steps"] = static_cast<double>(st.env_steps);
      out["episodes"] = static_cast<double>(st.episodes);
      out["updates"] = static_cast<double>(st.updates);
      out["wall_seconds"] = wall_before + seconds_here();
      out["charts/SPS"] = sps_here();
      if (row.episodes > 0) {
        out["charts/episodic_return"] = row.return_sum / row.episodes;
        out["charts/episodic_length"] = row.length_sum / row.episodes;
        if (spec.reports_win) out["charts/win_rate"] = row.wins / row.episodes;
      }
      for (const auto& [name, sc] : row.algo) out[name] = sc.first / sc.second;
      metrics.write(out);
      st.metrics_rows = metrics.rows_written();
      row = OpenRow{};
      advance_past(st.next_log, x.log.interval, st.env_steps);
    }
    st.open_row = row.to_json();
    if (last || st.env_steps >= st.next_checkpoint) {
      // Advance first: the checkpoint holds the next due step, so a resumed run does not
      // write another checkpoint after its first batch.
      advance_past(st.next_checkpoint, x.checkpoint.interval, st.env_steps);
      save();
      saved_at = st.env_steps;
    }
  };

  auto budget_spent = [&] {
    return st.env_steps >= x.train.env_steps ||
           (x.train.episodes > 0 && st.episodes >= x.train.episodes);
  };
  data::EpisodeBatch batch;
  bool stopped = false;
  while (!budget_spent()) {
    if (stop_requested() || (options.stop_when && options.stop_when(st.env_steps))) {
      stopped = true;
      break;
    }
    BatchResult result = runner.run(*algorithm, st.env_steps, /*explore=*/true, &batch);
    st.env_steps += result.env_steps;
    st.episodes += static_cast<int64_t>(result.episodes.size());
    for (const auto& e : result.episodes) row.add_episode(e);
    algorithm->observe(batch);
    for (const MetricRow& update : algorithm->train(st.env_steps, st.episodes)) {
      row.add_update(update);
      ++st.updates;
    }
    after_batch(budget_spent());
    progress.update(st.env_steps, st.episodes, sps_here(), describe_eval(st.last_eval));
  }
  // A budget of 0 env steps: evaluation only (scripted policies, untrained baselines).
  if (!stopped && st.last_eval.is_null()) after_batch(true);
  if (stopped && saved_at != st.env_steps) save();
  progress.finish();

  TrainResult result;
  result.finished = budget_spent();
  double wall = wall_before + seconds_here();
  const json& ev = st.last_eval;
  auto eval_value = [&](const char* key) { return ev.is_null() ? json(nullptr) : ev[key]; };
  result.summary = {
      {"name", x.name},
      {"env", x.env_name},
      {"algo", x.algo_name},
      {"seed", x.train.seed},
      {"num_envs", x.train.num_envs},
      {"finished", result.finished},
      {"env_steps", st.env_steps},
      {"episodes", st.episodes},
      {"updates", st.updates},
      {"wall_seconds", wall},
      {"sps", wall > 0 ? static_cast<double>(st.env_steps) / wall : 0.0},
      {"eval_episodes", x.eval.episodes},
      {"eval_env_steps", eval_value("env_steps")},
      {"eval_return_mean", eval_value("return_mean")},
      {"eval_return_std", eval_value("return_std")},
      {"eval_win_rate", eval_value("win_rate")},
      {"eval_end_step_mean", eval_value("end_step_mean")},
      {"optimal_end_step", spec.optimal_end_step > 0 ? json(spec.optimal_end_step) : json(nullptr)},
      {"best_eval_return", st.best_eval.is_null() ? json(nullptr) : st.best_eval["return_mean"]},
      {"best_eval_first_env_steps",
       st.best_eval.is_null() ? json(nullptr) : st.best_eval["env_steps"]},
  };
  write_json_file((fs::path(run_dir) / "summary.json").string(), result.summary);
  if (stopped)
    note(fmt::format("stopped at {} env steps; resume with: utopia resume {}", st.env_steps,
                     run_dir));
  else
    note(fmt::format("finished {} env steps in {}", st.env_steps, format_duration(wall)));
  return result;
}

}  // namespace utopia::runner
