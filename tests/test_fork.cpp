// Forks (`utopia fork`): a new run from another run's checkpoint, with part of the config
// changed; without changes it continues exactly as the source run did.
#include <algorithm>
#include <cmath>
#include <filesystem>

#include <catch2/catch.hpp>

#include "resume_check.h"
#include "run_test_util.h"
#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/fork.h"
#include "utopia/runner/run_dir.h"
#include "utopia/runner/trainer.h"

using namespace utopia;
namespace fs = std::filesystem;

namespace {

runner::TrainerOptions quiet() {
  runner::TrainerOptions o;
  o.quiet = true;
  return o;
}

// Trains a fork of `request` to its budget (or to `stop_at` env steps) in request.out.
runner::TrainResult train_fork(const runner::ForkRequest& request, int64_t stop_at = -1) {
  const runner::PreparedFork fork = runner::prepare_fork(request);
  auto options = quiet();
  options.fork = fork.source;
  if (stop_at >= 0) options.stop_when = [stop_at](int64_t steps) { return steps >= stop_at; };
  return runner::train(fork.experiment, fork.run_dir, options);
}

// QMIX on mmdp for 1600 env steps, a checkpoint every 400 (all kept).
runner::Experiment small_qmix_with_checkpoints() {
  auto config = test::small_qmix_config(1600, 1);
  config["checkpoint"] = {{"interval", 400}, {"keep", 10}};
  return runner::parse_experiment(config, "fork");
}

// A run of `x` to its budget in a fresh directory `name`.
std::string trained(const runner::Experiment& x, const std::string& name) {
  const std::string dir = test::fresh_dir(name);
  REQUIRE(runner::train(x, dir, quiet()).finished);
  return dir;
}

// The checkpoint of `run_dir` closest to the middle of its run.
CheckpointEntry middle_checkpoint(const std::string& run_dir) {
  auto all = list_checkpoints((fs::path(run_dir) / "checkpoints").string());
  REQUIRE(all.size() >= 3);
  return all[all.size() / 2 - (all.size() % 2 == 0 ? 1 : 0)];
}

std::vector<float> checkpoint_parameters(const runner::Experiment& x, const std::string& path) {
  auto algorithm = x.make_algorithm(x.make_env()->spec(), 0);
  runner::load_algorithm(path, x.config, *algorithm);
  return algorithm->parameter_snapshot();
}

float largest_change(const std::vector<float>& a, const std::vector<float>& b) {
  REQUIRE(a.size() == b.size());
  float most = 0;
  for (size_t i = 0; i < a.size(); ++i) most = std::max(most, std::abs(a[i] - b[i]));
  return most;
}

}  // namespace

TEST_CASE("a fork without changes continues as its source did, and resumes exactly",
          "[runner][fork]") {
  const auto x = small_qmix_with_checkpoints();
  const std::string source = trained(x, "fork_source");
  const CheckpointEntry middle = middle_checkpoint(source);
  REQUIRE(middle.env_steps > 0);
  REQUIRE(middle.env_steps < 1600);

  runner::ForkRequest request;
  request.source_run = source;
  request.checkpoint = middle.path;
  request.out = test::fresh_dir("fork_same");
  REQUIRE(train_fork(request).finished);
  REQUIRE(test::same_rows(test::timeless_rows(source), test::timeless_rows(*request.out)));
  REQUIRE(test::final_parameters(x, *request.out) == test::final_parameters(x, source));
  // Its first checkpoint is the loaded state, under its own config; fork.json says whence.
  REQUIRE(list_checkpoints((fs::path(*request.out) / "checkpoints").string()).front().env_steps ==
          middle.env_steps);
  const auto provenance = runner::read_json_file((fs::path(*request.out) / "fork.json").string());
  REQUIRE(provenance.at("source_run") == fs::absolute(source).lexically_normal().string());
  REQUIRE(provenance.at("checkpoint") == fs::absolute(middle.path).lexically_normal().string());
  REQUIRE(provenance.at("overrides").empty());

  // A fork stopped and resumed equals the uninterrupted fork.
  request.out = test::fresh_dir("fork_parts");
  REQUIRE_FALSE(train_fork(request, middle.env_steps + 300).finished);
  auto resume = quiet();
  resume.resume = true;
  REQUIRE(runner::train(x, *request.out, resume).finished);
  REQUIRE(test::same_rows(test::timeless_rows(source), test::timeless_rows(*request.out)));
  REQUIRE(test::final_parameters(x, *request.out) == test::final_parameters(x, source));
}

TEST_CASE("a fork's changes take effect from its checkpoint on, the optimizer's rate too",
          "[runner][fork]") {
  const auto x = small_qmix_with_checkpoints();
  const std::string source = trained(x, "fork_changes_source");
  const CheckpointEntry middle = middle_checkpoint(source);
  const std::vector<float> at_fork = checkpoint_parameters(x, middle.path);

  // QMIX's rate is set once, when its optimizer is built: the fork's must replace the one
  // the checkpoint's optimizer state holds. With no target update after the fork, every
  // parameter then moves by at most about 1e-8 per step; at the source's rate by far more.
  const auto fork_with = [&](const std::string& name, std::vector<std::string> overrides) {
    runner::ForkRequest request;
    request.source_run = source;
    request.checkpoint = middle.path;
    request.overrides = std::move(overrides);
    request.out = test::fresh_dir(name);
    REQUIRE(train_fork(request).finished);
    const auto forked = runner::parse_experiment(
        runner::read_json_file((fs::path(*request.out) / "config.json").string()), "fork");
    return std::pair{*request.out, test::final_parameters(forked, *request.out)};
  };
  const auto [slow_dir, slow] =
      fork_with("fork_slow", {"algo.lr=1e-8", "algo.target_update_interval=1000000"});
  const auto [same_rate_dir, same_rate] =
      fork_with("fork_same_rate", {"algo.target_update_interval=1000000"});
  REQUIRE(largest_change(at_fork, slow) < 1e-5);
  REQUIRE(largest_change(at_fork, same_rate) > 1e-3);

  // The rows up to the checkpoint are the source's; after it, the fork's own.
  const auto source_rows = test::timeless_rows(source), slow_rows = test::timeless_rows(slow_dir);
  REQUIRE(slow_rows.size() == source_rows.size());
  size_t before = 0;
  while (before < source_rows.size() && source_rows[before].at("env_steps") <= middle.env_steps)
    ++before;
  REQUIRE(before >= 2);
  REQUIRE(before < source_rows.size());
  const std::vector<MetricRow> head(source_rows.begin(), source_rows.begin() + before);
  REQUIRE(test::same_rows(head, {slow_rows.begin(), slow_rows.begin() + before}));
  REQUIRE_FALSE(test::same_rows(source_rows, slow_rows));
  const auto fork_config = runner::read_json_file((fs::path(slow_dir) / "config.json").string());
  REQUIRE(fork_config["algo"]["lr"] == 1e-8);
  REQUIRE(fork_config["algo"]["target_update_interval"] == 1000000);
}

TEST_CASE("a fork that cannot continue is refused before it writes anything", "[runner][fork]") {
  auto config = test::small_qmix_config(400, 1);
  const auto x = runner::parse_experiment(config, "fork");
  const std::string source = trained(x, "fork_refused_source");
  const std::string out = (fs::path(test::fresh_dir("fork_refused")) / "fork").string();
  const auto refused = [&](std::vector<std::string> overrides, std::string checkpoint) {
    runner::ForkRequest request;
    request.source_run = source;
    request.checkpoint = std::move(checkpoint);
    request.overrides = std::move(overrides);
    request.out = out;
    return request;
  };
  // The env and the seeds fix the episodes the checkpoint's counters index.
  REQUIRE_THROWS_WITH(runner::prepare_fork(refused({"env.wrappers.0.k=3"}, "latest")),
                      Catch::Contains("--set env.wrappers.0.k=3: a fork continues") &&
                          Catch::Contains("env, train.seed, train.num_envs"));
  REQUIRE_THROWS_AS(runner::prepare_fork(refused({"train.seed=2"}, "latest")), UserError);
  REQUIRE_THROWS_AS(runner::prepare_fork(refused({"train.num_envs=2"}, "latest")), UserError);
  // A key the config does not have, a network of another shape, a missing checkpoint.
  REQUIRE_THROWS_AS(runner::prepare_fork(refused({"algo.nope=1"}, "latest")), ConfigError);
  REQUIRE_THROWS_WITH(runner::prepare_fork(refused({"algo.rnn_hidden=32"}, "latest")),
                      Catch::Contains("does not fit this algorithm's networks"));
  REQUIRE_THROWS_AS(runner::prepare_fork(refused({}, source + "/checkpoints/none.utck")),
                    CheckpointError);
  REQUIRE_FALSE(fs::exists(out));
  // A source that is not a run.
  auto not_a_run = refused({}, "latest");
  not_a_run.source_run = test::fresh_dir("fork_not_a_run");
  REQUIRE_THROWS_WITH(runner::prepare_fork(not_a_run), Catch::Contains("has no config.json"));
  REQUIRE_FALSE(fs::exists(out));
}

TEST_CASE("a model-based fork without changes continues as its source did", "[runner][fork]") {
  // Every optimizer of UTOPIA (purifier, world model, actor, critic) and the scheduled
  // rates of the real update, past the end of imagination.
  auto config = test::small_qmix_config(400, 2);
  config["algo"] = {{"name", "utopia"},
                    {"prefill_steps", 60},
                    {"model_updates_per_step", 0.05},
                    {"behaviour_updates_per_step", 0.05},
                    {"behaviour_updates_until", 250},
                    {"model_updates_until", 250},
                    {"world_model",
                     {{"deter", 16}, {"hidden", 16}, {"groups", 4}, {"classes", 4}, {"embed", 16}}},
                    {"diffusion", {{"width", 16}}},
                    {"guidance", {{"hidden", 16}}},
                    {"behaviour",
                     {{"starts", 32},
                      {"hidden", 16},
                      {"real_episodes", 3},
                      {"lr_schedule", "linear"},
                      {"lr_decay_env_steps", 350},
                      {"entropy_schedule", "linear"},
                      {"entropy_final", 0.001},
                      {"entropy_decay_env_steps", 400}}}};
  // Checkpoints between log rows (every 100), so the fork's open row holds updates.
  config["checkpoint"] = {{"interval", 130}, {"keep", 10}};
  const auto x = runner::parse_experiment(config, "fork_model_based");
  const std::string source = trained(x, "fork_model_based_source");
  const CheckpointEntry middle = middle_checkpoint(source);
  REQUIRE(middle.env_steps % 100 != 0);
  runner::ForkRequest request;
  request.source_run = source;
  request.checkpoint = middle.path;
  request.out = test::fresh_dir("fork_model_based");
  REQUIRE(train_fork(request).finished);
  REQUIRE(test::same_rows(test::timeless_rows(source), test::timeless_rows(*request.out)));
  REQUIRE(test::final_parameters(x, *request.out) == test::final_parameters(x, source));

  // A constant entropy coefficient logs no losses/entropy_coef: the open row's sums of it
  // are dropped, and no row after the checkpoint has the column, where every row of the
  // source has a value.
  request.overrides = {"algo.behaviour.entropy_schedule=\"constant\""};
  request.out = test::fresh_dir("fork_model_based_constant");
  REQUIRE(train_fork(request).finished);
  const auto source_rows = test::timeless_rows(source);
  const auto constant_rows = test::timeless_rows(*request.out);
  REQUIRE(constant_rows.size() == source_rows.size());
  int after = 0;
  for (size_t i = 0; i < source_rows.size(); ++i) {
    if (source_rows[i].at("env_steps") <= middle.env_steps) continue;
    ++after;
    REQUIRE_FALSE(std::isnan(source_rows[i].at("losses/entropy_coef")));
    REQUIRE(constant_rows[i].count("losses/entropy_coef") == 0);
  }
  REQUIRE(after >= 2);
}
