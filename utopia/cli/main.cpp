// The `utopia` command. Exit codes (utopia/core/stop_signal.h, README): 0 success, 2 bad
// input (config, arguments, checkpoint), 1 failure, 130 stopped by a signal in good
// order (resumable), 3 stopped at once by a second signal.
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <optional>
#include <sstream>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include "envs/env_benchmark.h"
#include "envs/registry.h"
#include "utopia/algos/registry.h"
#include "utopia/bench/bench_runner.h"
#include "utopia/bench/report.h"
#include "utopia/bench/suite.h"
#include "utopia/core/config.h"
#include "utopia/core/errors.h"
#include "utopia/core/experiment_file.h"
#include "utopia/core/file_io.h"
#include "utopia/core/progress.h"
#include "utopia/core/rng.h"
#include "utopia/core/stop_signal.h"
#include "utopia/distributed/group.h"
#include "utopia/distributed/local_launch.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/evaluate.h"
#include "utopia/runner/evaluate_checkpoints.h"
#include "utopia/runner/experiment.h"
#include "utopia/runner/fork.h"
#include "utopia/runner/inspect_filter.h"
#include "utopia/runner/load_run.h"
#include "utopia/runner/render.h"
#include "utopia/runner/run_dir.h"
#include "utopia/runner/trainer.h"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace utopia;

namespace {

std::string number_or_na(const json& v, const char* format = "{:.2f}") {
  return v.is_null() ? "n/a" : fmt::format(fmt::runtime(format), v.get<double>());
}

void print_results(const json& s, const std::string& run_dir) {
  std::printf("\nresults: %s (%s on %s, seed %s)\n", s["name"].get<std::string>().c_str(),
              s["algo"].get<std::string>().c_str(), s["env"].get<std::string>().c_str(),
              s["seed"].dump().c_str());
  auto line = [](const char* key, const std::string& value) {
    std::printf("  %-22s %s\n", key, value.c_str());
  };
  line("env steps", s["env_steps"].dump());
  line("episodes", s["episodes"].dump());
  line("wall time", format_duration(s["wall_seconds"].get<double>()));
  line("SPS", number_or_na(s["sps"], "{:.0f}"));
  line("eval return", number_or_na(s["eval_return_mean"]) + " ± " +
                          number_or_na(s["eval_return_std"]) +
                          fmt::format(" ({} greedy episodes)", s["eval_episodes"].dump()));
  line("eval win rate", number_or_na(s["eval_win_rate"]));
  std::string end_step = number_or_na(s["eval_end_step_mean"]);
  if (s.contains("optimal_end_step") && !s["optimal_end_step"].is_null())
    end_step += fmt::format(" (optimum {})", s["optimal_end_step"].get<int>());
  line("eval end step", end_step);
  line("best eval return", number_or_na(s["best_eval_return"]) + " (first at " +
                               s["best_eval_first_env_steps"].dump() + " env steps)");
  line("run directory", run_dir);
}

// How a run is spread over processes: --nproc spawns local ranks; under a launcher
// (torchrun, srun) the environment says which rank this process is.
struct DistributedFlags {
  int nproc = 1;
  double timeout_seconds = 300;
  int64_t check_every = 100;
};

// This process's group, or null for one process. Throws UserError for --nproc that
// contradicts the launcher's WORLD_SIZE.
std::shared_ptr<distributed::Group> join_group(const DistributedFlags& flags) {
  const auto world = distributed::world_from_environment();
  if (!world || world->size == 1) return nullptr;
  if (flags.nproc > 1 && flags.nproc != world->size)
    throw UserError(fmt::format("--nproc {} contradicts the launcher's WORLD_SIZE {}.", flags.nproc,
                                world->size));
  distributed::GroupOptions options;
  options.timeout = std::chrono::milliseconds(static_cast<int64_t>(flags.timeout_seconds * 1000));
  return std::make_shared<distributed::Group>(*world, options);
}

bool launch_here(const DistributedFlags& flags) {
  return flags.nproc > 1 && !distributed::world_from_environment();
}

// Runs the same command line, without --nproc, as N local ranks; the worst way a rank
// ended decides the exit code (bad input, then failure, then a stop).
int launch_local_ranks(const DistributedFlags& flags, int argc, char** argv) {
  std::vector<std::string> command;
  for (int i = 0; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--nproc") {
      ++i;
      continue;
    }
    if (a.rfind("--nproc=", 0) == 0) continue;
    command.push_back(a);
  }
  const auto exits = distributed::run_local_ranks(flags.nproc, command);
  bool bad_input = false, failed = false, at_once = false, stopped = false;
  for (const auto& e : exits) {
    if (e.signal != 0) {
      std::fprintf(stderr, "error: rank %d was ended by signal %d (%s)\n", e.rank, e.signal,
                   strsignal(e.signal));
      failed = true;
    } else if (e.exit_code == kExitBadInput) {
      bad_input = true;
    } else if (e.exit_code == kExitStopped) {
      stopped = true;
    } else if (e.exit_code == kExitStoppedAtOnce) {
      at_once = true;
    } else if (e.exit_code != 0) {
      failed = true;
    }
  }
  if (bad_input) return kExitBadInput;
  if (failed) return kExitFailed;
  if (at_once) return kExitStoppedAtOnce;
  if (stopped) return kExitStopped;
  return kExitOk;
}

// The run directory every rank uses: rank 0's (it alone makes one).
std::string shared_run_dir(distributed::Group* group, const std::function<std::string()>& make) {
  if (group == nullptr) return make();
  std::string mine;
  if (group->rank() == 0) {
    try {
      mine = "ok:" + make();
    } catch (const std::exception& e) {
      mine = std::string("error:") + e.what();
      group->allgather(mine);
      throw;
    }
  }
  const std::string first = group->allgather(mine)[0];
  if (first.rfind("error:", 0) == 0)
    throw UserError("rank 0 could not make the run directory: " + first.substr(6));
  return first.substr(3);
}

int finish_training(const runner::TrainResult& result, const std::string& run_dir,
                    bool leader = true) {
  if (!leader) return result.finished ? kExitOk : kExitStopped;
  print_results(result.summary, run_dir);
  if (!result.finished) {
    std::fprintf(
        stderr,
        "stopped before the budget; the checkpoint is saved. Resume with: utopia resume %s\n",
        run_dir.c_str());
    return kExitStopped;
  }
  return 0;
}

int cmd_run(const std::string& file, const std::vector<std::string>& sets,
            std::optional<uint64_t> seed, const std::optional<std::string>& out, bool quiet,
            const DistributedFlags& flags) {
  runner::Experiment x = runner::load_experiment(file, sets, seed);
  runner::TrainerOptions options;
  options.group = join_group(flags);
  options.check_every = flags.check_every;
  std::string run_dir = shared_run_dir(
      options.group.get(), [&] { return runner::make_run_dir(x.name, x.train.seed, out); });
  options.quiet = quiet;
  return finish_training(runner::train(x, run_dir, options), run_dir,
                         !options.group || options.group->rank() == 0);
}

// What `utopia resume` may change before it continues: the budgets and when the run saves
// itself (none of them changes a number of the run).
struct ResumeChanges {
  std::optional<int64_t> env_steps, episodes, checkpoint_interval;
  std::optional<int> checkpoint_keep;
  std::optional<std::string> checkpoint_keep_steps;  // "25000,50000"; "" for none
  bool any() const {
    return env_steps || episodes || checkpoint_interval || checkpoint_keep || checkpoint_keep_steps;
  }
};

// "25000,50000" as env-step milestones ("" for none).
std::vector<int64_t> milestones_of(const std::string& text) {
  std::vector<int64_t> out;
  if (text.empty()) return out;
  if (text.back() == ',')  // getline would drop the empty last item
    throw UserError(fmt::format("--checkpoint-keep-steps \"{}\" ends with a comma.", text));
  std::stringstream items(text);
  for (std::string item; std::getline(items, item, ',');) {
    const bool digits = !item.empty() && item.size() <= 15 &&
                        std::all_of(item.begin(), item.end(),
                                    [](unsigned char ch) { return std::isdigit(ch) != 0; });
    if (!digits || std::stoll(item) < 1)
      throw UserError(fmt::format(
          "--checkpoint-keep-steps \"{}\": \"{}\" is not a positive number of env steps (expected "
          "milestones such as 25000,50000, or \"\" for none).",
          text, item));
    out.push_back(std::stoll(item));
  }
  return out;
}

int cmd_resume(const std::string& run_dir, const ResumeChanges& changes, bool quiet,
               const DistributedFlags& flags) {
  runner::Experiment x = runner::experiment_of_run(run_dir);
  runner::TrainerOptions options;
  options.group = join_group(flags);
  options.check_every = flags.check_every;
  if (changes.any()) {  // written once the checkpoint has loaded
    json config = x.config;
    if (changes.env_steps) config["train"]["env_steps"] = *changes.env_steps;
    if (changes.episodes) config["train"]["episodes"] = *changes.episodes;
    if (changes.checkpoint_interval)
      config["checkpoint"]["interval"] = *changes.checkpoint_interval;
    if (changes.checkpoint_keep) config["checkpoint"]["keep"] = *changes.checkpoint_keep;
    if (changes.checkpoint_keep_steps)
      config["checkpoint"]["keep_steps"] = milestones_of(*changes.checkpoint_keep_steps);
    x = runner::parse_experiment(config, x.name);
    options.rewrite_config = true;
  }
  options.resume = true;
  options.quiet = quiet;
  return finish_training(runner::train(x, run_dir, options), run_dir,
                         !options.group || options.group->rank() == 0);
}

int cmd_fork(const runner::ForkRequest& request, bool quiet) {
  runner::PreparedFork fork = runner::prepare_fork(request);
  runner::TrainerOptions options;
  options.fork = fork.source;
  options.quiet = quiet;
  return finish_training(runner::train(fork.experiment, fork.run_dir, options), fork.run_dir);
}

// An output file whose directory is missing or read-only fails before the work that fills it.
void require_writable_directory(const char* option, const std::string& path) {
  const std::filesystem::path dir = std::filesystem::absolute(path).parent_path();
  if (!std::filesystem::is_directory(dir) || ::access(dir.c_str(), W_OK) != 0)
    throw UserError(fmt::format("{} {}: the directory \"{}\" does not exist or is not writable.",
                                option, path, dir.string()));
}

// `utopia eval --checkpoint all`: one row per checkpoint as each finishes, and the table
// rewritten to `csv_path` after each, so a stop keeps the rows already evaluated.
int cmd_eval_every_checkpoint(const std::string& run_dir, std::optional<int> episodes,
                              const std::vector<std::string>& acting_sets,
                              const std::string& csv_path) {
  const runner::Experiment x = runner::experiment_of_run(run_dir);
  std::printf("greedy evaluation of %s (%s on %s), every checkpoint of %s\n", x.name.c_str(),
              x.algo_name.c_str(), x.env_name.c_str(), run_dir.c_str());
  for (const auto& set : acting_sets) std::printf("  %-16s %s\n", "set", set.c_str());
  std::printf("  %-16s %d\n", "episodes", episodes.value_or(x.eval.episodes));
  std::printf("  %12s  %18s  %8s  %8s  %8s\n", "env steps", "return", "win rate", "end step",
              "length");
  std::fflush(stdout);
  // A table that could not be written fails before any evaluation (an existing table is
  // replaced only once the first row is in).
  if (!csv_path.empty()) require_writable_directory("--csv", csv_path);
  auto optional_field = [](const std::optional<double>& v, const char* format) {
    return v ? fmt::format(format, *v) : std::string("n/a");
  };
  runner::evaluate_every_checkpoint(
      run_dir, episodes, acting_sets, [&](const std::vector<runner::CheckpointEvaluation>& rows) {
        const runner::CheckpointEvaluation& row = rows.back();
        const runner::EvalResult& r = row.result;
        std::printf("  %12lld  %18s  %8s  %8s  %8.2f\n", static_cast<long long>(row.env_steps),
                    fmt::format("{:.3f} ± {:.3f}", r.return_mean, r.return_std).c_str(),
                    optional_field(r.win_rate, "{:.3f}").c_str(),
                    optional_field(r.end_step_mean, "{:.2f}").c_str(), r.length_mean);
        std::fflush(stdout);
        if (!csv_path.empty())
          write_file_atomically(csv_path, runner::checkpoint_evaluations_csv(rows));
      });
  if (!csv_path.empty()) std::printf("  %-16s %s\n", "table", csv_path.c_str());
  return 0;
}

int cmd_eval(const std::string& run_dir, std::optional<int> episodes, const std::string& which,
             const std::vector<std::string>& acting_sets, const std::string& csv_path,
             const std::string& actions_path) {
  if (which == "all" && !actions_path.empty())
    throw UserError("--actions writes one checkpoint's episodes: not with --checkpoint all.");
  if (which == "all") return cmd_eval_every_checkpoint(run_dir, episodes, acting_sets, csv_path);
  if (!csv_path.empty())
    throw UserError("--csv writes the table of every checkpoint: it needs --checkpoint all.");
  if (!actions_path.empty()) require_writable_directory("--actions", actions_path);
  runner::LoadedRun run = runner::load_run(run_dir, which, acting_sets);
  const runner::Experiment& x = run.experiment;
  auto& algorithm = run.algorithm;
  const std::string& path = run.checkpoint;
  int n = episodes.value_or(x.eval.episodes);
  runner::EvalResult r = runner::Evaluator(x.make_env, n, runner::eval_seed(x.train.seed),
                                           /*interruptible=*/true)
                             .keep_episodes(!actions_path.empty())
                             .evaluate(*algorithm);
  if (!actions_path.empty())
    write_file_atomically(actions_path, runner::played_episodes_csv(r.played, run.spec.n_agents));
  std::printf("greedy evaluation of %s (%s on %s), checkpoint %s\n", x.name.c_str(),
              x.algo_name.c_str(), x.env_name.c_str(), path.c_str());
  for (const auto& set : acting_sets) std::printf("  %-16s %s\n", "set", set.c_str());
  std::printf("  %-16s %d\n", "episodes", r.episodes);
  std::printf("  %-16s %.3f ± %.3f\n", "return", r.return_mean, r.return_std);
  std::printf("  %-16s %s\n", "win rate",
              r.win_rate ? fmt::format("{:.3f}", *r.win_rate).c_str() : "n/a");
  std::printf("  %-16s %s\n", "end step",
              r.end_step_mean ? fmt::format("{:.2f}", *r.end_step_mean).c_str() : "n/a");
  std::printf("  %-16s %.2f\n", "length", r.length_mean);
  if (!actions_path.empty()) std::printf("  %-16s %s\n", "actions", actions_path.c_str());
  return 0;
}

int cmd_inspect_filter(const std::string& run_dir, const std::string& which,
                       const runner::InspectFilterOptions& options, bool as_json) {
  runner::LoadedRun run = runner::load_run(run_dir, which);
  const runner::Experiment& x = run.experiment;
  const std::string& path = run.checkpoint;
  json report = runner::inspect_filter(*run.algorithm, run.spec, options);
  if (as_json) {
    std::printf("%s\n", report.dump(2).c_str());
    return 0;
  }
  std::printf("purifier of %s (%s, purifier %s on %s), checkpoint %s\n", x.name.c_str(),
              x.algo_name.c_str(), report["purifier"].get<std::string>().c_str(),
              x.env_name.c_str(), path.c_str());
  std::printf("relative sensitivity of the purified observation to each group's inputs (%s step)\n",
              report["sweep"][0]["step"].get<std::string>().c_str());
  std::printf("  %-12s %-8s %-6s", "purify_from", "scale", "power");
  for (const auto& g : report["groups"]) std::printf(" %12s", g["name"].get<std::string>().c_str());
  std::printf("\n");
  for (const auto& e : report["sweep"]) {
    std::printf("  %-12lld %-8.3g %-6.3g", static_cast<long long>(e["purify_from"].get<int64_t>()),
                e["scale"].get<double>(), e["purity_power"].get<double>());
    for (const auto& g : report["groups"])
      std::printf(" %12.3f", e["sensitivity"][g["name"].get<std::string>()].get<double>());
    std::printf("\n");
  }
  const json& first = report["sweep"][0];
  const bool has_split = report.contains("split");
  std::printf("by feature: sensitivity at purify_from %lld, scale %.3g, power %.3g%s\n",
              static_cast<long long>(first["purify_from"].get<int64_t>()),
              first["scale"].get<double>(), first["purity_power"].get<double>(),
              has_split ? "; learned split of agent 0 (w_x relevant, w_y transition-irrelevant, "
                          "w_z reward-irrelevant)"
                        : "");
  std::printf("  %-24s %11s%s\n", "feature", "sensitivity", has_split ? "    w_x   w_y   w_z" : "");
  for (const json& name : report["features"]) {  // in the observation's order
    const std::string feature = name.get<std::string>();
    const json& value = first.at("feature_sensitivity").at(feature);
    const std::string kept = value.is_null() ? "-" : fmt::format("{:.3f}", value.get<double>());
    std::string split;
    if (has_split) {
      const json& w = report.at("split").at(feature);
      split = fmt::format("  {:.3f} {:.3f} {:.3f}", w[0].get<double>(), w[1].get<double>(),
                          w[2].get<double>());
    }
    std::printf("  %-24s %11s%s\n", feature.c_str(), kept.c_str(), split.c_str());
  }
  if (report.contains("drop_test")) {
    const json& drop = report["drop_test"];
    std::printf(
        "the split's test on sets of features: the guidance predictors' mean squared error with "
        "the set dropped to its mean, %s rows (%.0f)\n",
        drop["split_test"] == "held_out" ? "on the held-out episodes'" : "on the replay's",
        drop["sets"][0]["rows"].get<double>());
    std::printf("  %-24s %8s %11s %11s %11s\n", "dropped", "features", "transition", "reward",
                "value");
    for (const json& set : drop["sets"])
      std::printf("  %-24s %8.1f %11.4g %11.4g %11.4g\n", set["dropped"].get<std::string>().c_str(),
                  set["features"].get<double>(), set["transition"].get<double>(),
                  set["reward"].get<double>(), set["value"].get<double>());
  }
  return 0;
}

int cmd_digest(const std::string& run_dir, const std::string& which) {
  runner::LoadedRun run = runner::load_run(run_dir, which);
  const std::vector<float> parameters = run.algorithm->parameter_snapshot();
  std::printf("parameters %zu\nfnv1a64 %016llx\ncheckpoint %s\n", parameters.size(),
              static_cast<unsigned long long>(runner::parameter_digest(parameters)),
              run.checkpoint.c_str());
  return 0;
}

int cmd_list() {
  auto print_entries = [](const char* title, const std::vector<envs::CatalogEntry>& entries) {
    std::printf("%s:\n", title);
    for (const auto& e : entries) {
      std::printf("  %-24s %s\n", e.name.c_str(), e.description.c_str());
      if (!e.variants.empty()) {
        std::string v;
        for (const auto& s : e.variants) v += (v.empty() ? "" : ", ") + s;
        std::printf("  %-24s variants: %s\n", "", v.c_str());
      }
    }
  };
  print_entries("environments", envs::env_catalog());
  print_entries("wrappers", envs::wrapper_catalog());
  print_entries("algorithms", algos::algorithm_catalog());
  std::printf("experiments:\n");
  std::vector<fs::path> dirs = {"experiments", fs::path(UTOPIA_SOURCE_DIR) / "experiments"};
  for (const auto& dir : dirs) {
    if (!fs::is_directory(dir)) continue;
    std::vector<std::string> files;
    for (const auto& entry : fs::directory_iterator(dir))
      if (entry.path().extension() == ".json") files.push_back(entry.path().string());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      std::string description;
      try {
        description = runner::load_experiment(f).description;
      } catch (const std::exception& e) {
        description = std::string("(invalid: ") + e.what() + ")";
      }
      std::printf("  %-40s %s\n", f.c_str(), description.c_str());
    }
    break;
  }
  return 0;
}

int cmd_envbench(const std::string& env_name, const std::string& map,
                 const std::vector<std::string>& sets, int num_envs, int64_t steps, bool no_obs,
                 bool as_json) {
  json input = {{"name", env_name}};
  if (!map.empty()) input["map"] = map;
  for (const auto& s : sets) apply_override(input, s);
  json resolved;
  ConfigReader reader(input, resolved, "env");
  envs::EnvMaker maker = envs::parse_env_config(reader);
  check_unknown_keys(input, resolved, "env");
  envs::EnvBenchmarkOptions options;
  options.num_envs = num_envs;
  options.steps = steps;
  options.read_obs = !no_obs;
  envs::EnvBenchmarkResult r = envs::benchmark_env(maker, options);
  json out = {{"env", env_name},
              {"map", map.empty() ? json(nullptr) : json(map)},
              {"num_envs", num_envs},
              {"read_obs", !no_obs},
              {"env_steps", r.env_steps},
              {"episodes", r.episodes},
              {"seconds", r.seconds},
              {"env_steps_per_s", r.env_steps_per_s},
              {"agent_steps_per_s", r.agent_steps_per_s}};
  if (as_json) {
    std::printf("%s\n", out.dump().c_str());
  } else {
    const std::string where =
        env_name == "external" ? fmt::format("with {} child processes", num_envs)
        : num_envs == 1        ? std::string("on one thread")
                               : fmt::format("on one thread, {} copies in turn", num_envs);
    std::printf("%s%s: %lld env steps (%lld episodes) in %.2f s %s%s\n", env_name.c_str(),
                map.empty() ? "" : (" " + map).c_str(), static_cast<long long>(r.env_steps),
                static_cast<long long>(r.episodes), r.seconds, where.c_str(),
                no_obs ? " (observations not read)" : " (observations and state read every step)");
    std::printf("  env steps/s    %.0f\n  agent steps/s  %.0f\n", r.env_steps_per_s,
                r.agent_steps_per_s);
  }
  return 0;
}

int cmd_render(const std::string& map, const std::string& policy, const std::string& which,
               const std::string& out_path, uint64_t seed, int still_frame) {
  runner::RenderOptions options;
  options.map = map;
  options.seed = seed;
  options.still_frame = still_frame;
  std::unique_ptr<algos::Algorithm> algorithm;
  envs::EnvMaker maker;
  if (policy == "heuristic" || policy == "heuristic_obs" || policy == "random") {
    if (which != "latest")
      throw UserError(
          fmt::format("--checkpoint \"{}\": a checkpoint belongs to a run "
                      "directory, not to --policy {}.",
                      which, policy));
    // Exactly what the shipped file of that name plays, on the given map.
    const fs::path file =
        fs::path(UTOPIA_SOURCE_DIR) / "experiments" / ("smacsim_" + policy + ".json");
    runner::Experiment x = runner::load_experiment(file.string(), {"env.map=" + map}, seed);
    maker = x.make_env;
    algorithm = x.make_algorithm(maker()->spec(), seed);
  } else {  // a run directory: its env (map included) and the chosen checkpoint
    if (!fs::is_directory(policy))
      throw UserError(
          fmt::format("--policy \"{}\": expected heuristic, heuristic_obs, random or a "
                      "run directory.",
                      policy));
    if (runner::experiment_of_run(policy).env_name != "smacsim")
      throw UserError("utopia render draws smacsim episodes only.");
    runner::LoadedRun run = runner::load_run(policy, which);
    maker = run.experiment.make_env;
    algorithm = std::move(run.algorithm);
  }
  runner::RenderResult r = runner::render_episode(*algorithm, maker, options, out_path);
  std::printf("wrote %s: %d steps, return %.2f, %s\n", out_path.c_str(), r.steps, r.episode_return,
              r.won ? "won" : "not won");
  return 0;
}

void print_report(const bench::ReportResult& r) {
  for (const auto& f : r.written) std::printf("wrote %s\n", f.c_str());
  if (!r.plot_problem.empty())
    std::fprintf(stderr, "warning: no plots or index.html: %s (install python3-matplotlib)\n",
                 r.plot_problem.c_str());
}

int cmd_bench(bench::BenchOptions options) {
  options.utopia = fs::read_symlink("/proc/self/exe").string();
  const char* ci = std::getenv("CI");
  options.plain_progress = ci != nullptr && std::string(ci) == "true";
  bench::BenchResult r = bench::run_bench(options);
  if (options.cell >= 0) return r.cell_exit_code;
  if (options.launcher == bench::Launcher::slurm) {
    if (r.submitted == 0)
      std::printf("suite %s: every cell is done; nothing to submit\n", r.dir.c_str());
    else
      std::printf(
          "suite %s: %d cells submitted as Slurm job array %s (%d already done); when squeue -j "
          "%s lists none: utopia report %s\n",
          r.dir.c_str(), r.submitted, r.slurm_job.c_str(), r.done, r.slurm_job.c_str(),
          r.dir.c_str());
    return kExitOk;
  }
  std::printf("suite %s: %d cells done, %d failed, %d left\n", r.dir.c_str(), r.done, r.failed,
              r.left);
  if (r.stopped) {
    std::fprintf(stderr,
                 "stopped: every running cell saved its checkpoint; the same command "
                 "resumes the suite.\n");
    return kExitStopped;
  }
  print_report(r.report);
  return r.failed > 0 ? kExitFailed : kExitOk;
}

int cmd_bench_list(const bench::BenchOptions& options) {
  bench::Suite suite = bench::load_suite(options.suite, options.sets, options.preset);
  for (const bench::Cell& c : suite.cells)
    std::printf("%-40s %-28s env_steps %-8lld episodes %lld\n", c.id.c_str(),
                fs::path(c.experiment).filename().c_str(), static_cast<long long>(c.env_steps),
                static_cast<long long>(c.episodes));
  std::printf("%zu cells (%s preset)\n", suite.cells.size(), suite.preset.c_str());
  return kExitOk;
}

int cmd_report(const std::string& dir) {
  print_report(bench::write_report(dir));
  return kExitOk;
}

int cmd_plot(const std::vector<std::string>& run_dirs, const std::string& out,
             const std::string& metric) {
  for (const auto& d : run_dirs)
    if (!fs::exists(fs::path(d) / "metrics.jsonl"))
      throw UserError(fmt::format("\"{}\" is not a run directory: it has no metrics.jsonl.", d));
  std::vector<std::string> args = {"runs", "--out", out, "--metric", metric};
  args.insert(args.end(), run_dirs.begin(), run_dirs.end());
  std::string problem = bench::run_plot_script(args);
  if (!problem.empty()) throw std::runtime_error(problem);
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  // First: a signal during start-up (loading LibTorch, reading a run) is a stop request
  // too, honoured at the first check, not a kill by the default action.
  install_stop_handlers();
  CLI::App app{"utopia: model-based cooperative multi-agent RL on LibTorch"};
  app.require_subcommand(1);

  std::string file, run_dir, which = "latest";
  std::vector<std::string> sets;
  std::optional<uint64_t> seed;
  std::optional<std::string> out;
  ResumeChanges resume_changes;
  std::optional<int> episodes;
  bool quiet = false;

  CLI::App* run = app.add_subcommand("run", "run an experiment file");
  run->add_option("file", file, "experiment JSON file")->required();
  run->add_option("--set", sets, "override a config key: PATH=VALUE (VALUE is JSON)");
  run->add_option("--seed", seed, "the run's seed (train.seed)");
  run->add_option("--out", out, "run directory (default runs/<name>/seed<N>-<time>)");
  run->add_flag("--quiet", quiet, "no progress line or log on stderr");
  DistributedFlags dist;
  auto add_distributed = [&dist](CLI::App* cmd) {
    cmd->add_option("--nproc", dist.nproc,
                    "data parallel over N local processes (under torchrun or srun: their ranks)")
        ->check(CLI::Range(1, 1024));
    cmd->add_option("--dist-timeout", dist.timeout_seconds,
                    "seconds a rank waits for the others before the run stops with an error")
        ->capture_default_str()
        ->check(CLI::Range(1.0, 86400.0));
    cmd->add_option("--check-every", dist.check_every,
                    "updates between checks that every rank holds the same parameters (0: none)")
        ->capture_default_str()
        ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  };
  add_distributed(run);

  CLI::App* resume = app.add_subcommand("resume", "continue a run from its latest checkpoint");
  resume->add_option("run_dir", run_dir, "run directory")->required();
  resume->add_option("--env-steps", resume_changes.env_steps,
                     "raise the budget (train.env_steps) first");
  resume->add_option("--episodes", resume_changes.episodes,
                     "set the episode budget (train.episodes, 0: none) first");
  resume
      ->add_option("--checkpoint-interval", resume_changes.checkpoint_interval,
                   "env steps between checkpoints from here on (checkpoint.interval)")
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  resume
      ->add_option("--checkpoint-keep", resume_changes.checkpoint_keep,
                   "newest checkpoints kept from here on (checkpoint.keep)")
      ->check(CLI::Range(1, 1000));
  resume->add_option("--checkpoint-keep-steps", resume_changes.checkpoint_keep_steps,
                     "env-step milestones; the earliest checkpoint at or past each is kept as well "
                     "(checkpoint.keep_steps), e.g. 25000,50000; \"\" for none");
  resume->add_flag("--quiet", quiet, "no progress line or log on stderr");
  add_distributed(resume);

  runner::ForkRequest fork_request;
  CLI::App* fork_cmd = app.add_subcommand(
      "fork", "a new run from another run's checkpoint, with --set changes (one process)");
  fork_cmd->add_option("run_dir", fork_request.source_run, "the run to fork")->required();
  fork_cmd
      ->add_option("--checkpoint", fork_request.checkpoint,
                   "latest, or a checkpoint file of that run")
      ->capture_default_str();
  fork_cmd->add_option("--set", fork_request.overrides,
                       "override a config key: PATH=VALUE (VALUE is JSON; not env.*, train.seed, "
                       "train.num_envs)");
  fork_cmd->add_option("--out", fork_request.out,
                       "the fork's run directory (default runs/<name>/seed<N>-<time>)");
  fork_cmd->add_flag("--quiet", quiet, "no progress line or log on stderr");

  CLI::App* eval = app.add_subcommand("eval", "greedy evaluation of a saved policy");
  eval->add_option("run_dir", run_dir, "run directory")->required();
  eval->add_option("--episodes", episodes, "episodes (default: the config's eval.episodes)")
      ->check(CLI::Range(1, 1 << 30));
  eval->add_option("--checkpoint", which,
                   "latest, a checkpoint file, or all (every checkpoint, oldest first)");
  std::string eval_csv;
  eval->add_option("--csv", eval_csv, "with --checkpoint all: write the table to this CSV file");
  std::string eval_actions;
  eval->add_option("--actions", eval_actions,
                   "write every episode's joint actions to this CSV file (episode, won, length, "
                   "return, step, agent, action)");
  std::vector<std::string> eval_sets;
  eval->add_option("--set", eval_sets,
                   fmt::format("set a key of how the policy acts: PATH=VALUE (one of: {})",
                               fmt::join(runner::acting_only_keys(), ", ")));

  CLI::App* digest = app.add_subcommand(
      "digest", "parameter count and digest of a saved policy (equal digests: identical bits)");
  digest->add_option("run_dir", run_dir, "run directory")->required();
  digest->add_option("--checkpoint", which, "latest, or a checkpoint file");

  CLI::App* list =
      app.add_subcommand("list", "environments, wrappers, algorithms, experiment files");

  std::string bench_env = "smacsim", bench_map;
  std::vector<std::string> bench_sets;
  int bench_envs = 1;
  int64_t bench_steps = 1000000;
  bool bench_no_obs = false, bench_json = false;
  CLI::App* envbench =
      app.add_subcommand("envbench", "env-only throughput under a uniform random policy");
  envbench->add_option("--env", bench_env, "environment name")->capture_default_str();
  envbench->add_option("--map", bench_map, "map (smacsim)");
  envbench->add_option("--set", bench_sets,
                       "an env key: PATH=VALUE (VALUE is JSON), e.g. command='[\"python3\", ...]'");
  envbench->add_option("--envs", bench_envs, "env copies stepped in turn")
      ->capture_default_str()
      ->check(CLI::Range(1, 4096));
  envbench->add_option("--steps", bench_steps, "env steps in all")
      ->capture_default_str()
      ->check(CLI::Range(int64_t{1}, int64_t{1} << 40));
  envbench->add_flag("--no-obs", bench_no_obs, "do not read observations and state");
  envbench->add_flag("--json", bench_json, "print one JSON object");

  runner::InspectFilterOptions inspect_options;
  bool inspect_json = false;
  std::string inspect_checkpoint = "latest";
  CLI::App* inspect = app.add_subcommand(
      "inspect-filter", "what a model-based run's purifier keeps and filters, per feature group");
  inspect->add_option("run_dir", run_dir, "run directory")->required();
  inspect->add_option("--episodes", inspect_options.episodes, "replay episodes to use")
      ->capture_default_str();
  inspect->add_option("--purify-from", inspect_options.purify_from,
                      "noise steps d* to sweep (default: the run's)");
  inspect->add_option("--scale", inspect_options.scales,
                      "guidance scales to sweep (default: the run's)");
  inspect->add_option("--purity-power", inspect_options.purity_powers,
                      "powers p on the purity weights (w_y + w_z)^p to sweep (default: the run's)");
  inspect->add_option("--step", inspect_options.step, "guidance step rule (default: the run's)")
      ->check(CLI::IsMember({"first_order", "exact"}));
  inspect->add_option("--seed", inspect_options.seed, "sampling seed")->capture_default_str();
  inspect
      ->add_option("--checkpoint", inspect_checkpoint,
                   "the checkpoint to inspect: latest, or a checkpoint file")
      ->capture_default_str();
  inspect->add_flag("--json", inspect_json, "print the report as JSON");

  std::string render_map = "3m", render_policy = "heuristic", render_checkpoint = "latest",
              render_out;
  uint64_t render_seed = 0;
  int render_frame = -1;
  CLI::App* render = app.add_subcommand("render", "one smacsim episode as an animated SVG");
  render->add_option("--map", render_map, "map (ignored for a run directory: its own)")
      ->capture_default_str();
  render
      ->add_option("--policy", render_policy,
                   "heuristic (SMAC's heuristic_ai), heuristic_obs, random, or a run directory")
      ->capture_default_str();
  render
      ->add_option("--checkpoint", render_checkpoint,
                   "a run directory's checkpoint: latest, or a checkpoint file")
      ->capture_default_str();
  render->add_option("--out", render_out, "output file (.svg)")->required();
  render->add_option("--seed", render_seed, "episode seed")->capture_default_str();
  render->add_option("--frame", render_frame, "a still picture after this many steps instead");

  bench::BenchOptions bench_options;
  CLI::App* bench_cmd = app.add_subcommand(
      "bench", "run a benchmark suite: its cells in parallel, resumable, then its report");
  bench_cmd->add_option("suite", bench_options.suite, "suite JSON file")->required();
  bench_cmd->add_option("--preset", bench_options.preset, "budget preset (quick, full, ...)")
      ->capture_default_str();
  bench_cmd->add_option("--jobs", bench_options.jobs, "cells at once (default: the cores)")
      ->check(CLI::Range(1, 256));
  bench_cmd->add_option("--out", bench_options.out,
                        "suite directory (default bench/<suite>-<preset>)");
  bench_cmd->add_option("--set", bench_options.sets, "override a suite key: PATH=VALUE");
  bench_cmd->add_flag("--quiet", bench_options.quiet, "no progress line");
  std::string bench_launcher = "local";
  bench_cmd
      ->add_option("--launcher", bench_launcher,
                   "local (cells here, --jobs at a time) or slurm (a job array through sbatch)")
      ->capture_default_str()
      ->check(CLI::IsMember({"local", "slurm"}));
  bench_cmd->add_option("--slurm-arg", bench_options.slurm_args,
                        "an sbatch option for every task, e.g. --slurm-arg=--time=2:00:00");
  bench_cmd
      ->add_option("--cell", bench_options.cell,
                   "run only the cell of this index (what each Slurm task runs)")
      ->check(CLI::Range(0, 1 << 20));
  bool bench_list = false;
  bench_cmd->add_flag("--list", bench_list, "validate the suite and list its cells; run nothing");

  std::string report_dir;
  CLI::App* report = app.add_subcommand(
      "report", "aggregate a suite directory: results.csv, summary.csv, results.md, plots");
  report->add_option("dir", report_dir, "suite directory")->required();

  std::vector<std::string> plot_runs;
  std::string plot_out = "plots", plot_metric = "eval/return_mean";
  CLI::App* plot = app.add_subcommand("plot", "learning curves of single runs (PNG and SVG)");
  plot->add_option("run_dirs", plot_runs, "run directories")->required();
  plot->add_option("--out", plot_out, "output directory")->capture_default_str();
  plot->add_option("--metric", plot_metric, "metrics column")->capture_default_str();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    int code = app.exit(e);
    return code == 0 ? 0 : 2;
  }

  try {
    if ((run->parsed() || resume->parsed()) && launch_here(dist))
      return launch_local_ranks(dist, argc, argv);
    if (run->parsed()) return cmd_run(file, sets, seed, out, quiet, dist);
    if (resume->parsed()) return cmd_resume(run_dir, resume_changes, quiet, dist);
    if (fork_cmd->parsed()) return cmd_fork(fork_request, quiet);
    if (eval->parsed())
      return cmd_eval(run_dir, episodes, which, eval_sets, eval_csv, eval_actions);
    if (digest->parsed()) return cmd_digest(run_dir, which);
    if (list->parsed()) return cmd_list();
    if (bench_cmd->parsed()) {
      bench_options.launcher =
          bench_launcher == "slurm" ? bench::Launcher::slurm : bench::Launcher::local;
    }
    if (bench_cmd->parsed())
      return bench_list ? cmd_bench_list(bench_options) : cmd_bench(bench_options);
    if (report->parsed()) return cmd_report(report_dir);
    if (plot->parsed()) return cmd_plot(plot_runs, plot_out, plot_metric);
    if (inspect->parsed())
      return cmd_inspect_filter(run_dir, inspect_checkpoint, inspect_options, inspect_json);
    if (render->parsed())
      return cmd_render(render_map, render_policy, render_checkpoint, render_out, render_seed,
                        render_frame);
    if (envbench->parsed())
      return cmd_envbench(bench_env, bench_map, bench_sets, bench_envs, bench_steps, bench_no_obs,
                          bench_json);
  } catch (const UserError& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return kExitBadInput;
  } catch (const Interrupted& e) {
    std::fprintf(stderr, "stopped: %s\n", e.what());
    return kExitStopped;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return kExitFailed;
  }
  return 0;
}
