// `utopia eval --checkpoint all`: every checkpoint evaluated as a single `eval` would, and
// its table; `utopia eval --actions`: the episodes as played.
#include <filesystem>

#include <catch2/catch.hpp>

#include "run_test_util.h"
#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"
#include "utopia/data/episode_batch.h"
#include "utopia/runner/episode_runner.h"
#include "utopia/runner/evaluate.h"
#include "utopia/runner/evaluate_checkpoints.h"
#include "utopia/runner/load_run.h"
#include "utopia/runner/trainer.h"

using namespace utopia;
namespace fs = std::filesystem;

TEST_CASE("every checkpoint: oldest first, each row what a single evaluation gives",
          "[runner][eval]") {
  auto config = test::small_qmix_config(900, 1);
  config["checkpoint"] = {{"interval", 300}, {"keep", 10}};
  const auto x = runner::parse_experiment(config, "sweep");
  const std::string dir = test::fresh_dir("evaluate_checkpoints");
  runner::TrainerOptions quiet;
  quiet.quiet = true;
  REQUIRE(runner::train(x, dir, quiet).finished);
  const auto files = list_checkpoints((fs::path(dir) / "checkpoints").string());
  REQUIRE(files.size() >= 3);

  size_t seen = 0;
  const auto rows = runner::evaluate_every_checkpoint(
      dir, 4, {},
      [&](const std::vector<runner::CheckpointEvaluation>& so_far) { seen = so_far.size(); });
  REQUIRE(seen == files.size());
  REQUIRE(rows.size() == files.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    INFO("checkpoint " << files[i].path);
    CHECK(rows[i].env_steps == files[i].env_steps);
    CHECK(rows[i].checkpoint == files[i].path);
    runner::LoadedRun run = runner::load_run(dir, files[i].path);
    const auto single = runner::evaluate(*run.algorithm, run.experiment.make_env, 4,
                                         runner::eval_seed(run.experiment.train.seed));
    CHECK(rows[i].result.episodes == 4);
    CHECK(rows[i].result.return_mean == single.return_mean);
    CHECK(rows[i].result.return_std == single.return_std);
    CHECK(rows[i].result.end_step_mean == single.end_step_mean);
  }

  // A key the policy learned (not acting-only) is refused before any evaluation.
  REQUIRE_THROWS_AS(
      runner::evaluate_every_checkpoint(dir, 1, {"algo.lr=0.1"}, [&](const auto&) { FAIL(); }),
      UserError);
}

TEST_CASE("every checkpoint: a run without checkpoints is refused", "[runner][eval]") {
  auto config = test::small_qmix_config(200, 1);
  const auto x = runner::parse_experiment(config, "no_checkpoint");
  const std::string dir = test::fresh_dir("evaluate_no_checkpoint");
  runner::TrainerOptions quiet;
  quiet.quiet = true;
  REQUIRE(runner::train(x, dir, quiet).finished);
  for (const auto& f : list_checkpoints((fs::path(dir) / "checkpoints").string()))
    fs::remove(f.path);
  REQUIRE_THROWS_WITH(runner::evaluate_every_checkpoint(dir, 1, {}),
                      Catch::Contains("has no checkpoint"));
}

TEST_CASE("every checkpoint: the CSV table", "[runner][eval]") {
  runner::CheckpointEvaluation smac{5000, "/runs/a/checkpoints/ckpt-000000005000.utck", {}};
  smac.result.episodes = 32;
  smac.result.return_mean = 18.5;
  smac.result.return_std = 0.25;
  smac.result.win_rate = 0.875;
  smac.result.length_mean = 31.5;
  runner::CheckpointEvaluation toy{300, "ckpt-000000000300.utck", {}};
  toy.result.episodes = 4;
  toy.result.return_mean = -1.0;
  toy.result.end_step_mean = 5.0;
  toy.result.length_mean = 5.0;
  CHECK(runner::checkpoint_evaluations_csv({smac, toy}) ==
        "env_steps,checkpoint,episodes,return_mean,return_std,win_rate,end_step_mean,"
        "length_mean\n"
        "5000,ckpt-000000005000.utck,32,18.5,0.25,0.875,,31.5\n"
        "300,ckpt-000000000300.utck,4,-1,0,,5,5\n");
  CHECK(runner::checkpoint_evaluations_csv({}) ==
        "env_steps,checkpoint,episodes,return_mean,return_std,win_rate,end_step_mean,"
        "length_mean\n");
}

TEST_CASE("evaluation keeps every episode's joint actions when asked (`utopia eval --actions`)",
          "[runner][eval]") {
  const auto x = runner::parse_experiment(test::small_qmix_config(100, 1), "kept");
  const auto spec = x.make_env()->spec();
  auto algorithm = x.make_algorithm(spec, 0);
  const uint64_t seed = runner::eval_seed(x.train.seed);
  const auto plain = runner::Evaluator(x.make_env, 3, seed).evaluate(*algorithm);
  const auto kept = runner::Evaluator(x.make_env, 3, seed).keep_episodes(true).evaluate(*algorithm);
  REQUIRE(plain.played.empty());
  REQUIRE(kept.played.size() == 3);
  CHECK(kept.return_mean == plain.return_mean);  // keeping changes nothing it measures
  CHECK(kept.length_mean == plain.length_mean);
  // The same three episodes played by a runner of its own, recorded.
  runner::EpisodeRunner runner(x.make_env, 3, seed);
  data::EpisodeBatch record;
  auto batch = runner.run(*algorithm, 0, /*explore=*/false, &record);
  const int64_t n = spec.n_agents, limit = spec.episode_limit;
  double return_sum = 0;
  for (size_t k = 0; k < 3; ++k) {
    const auto& e = kept.played[k];
    CHECK(e.length == record.length[k]);
    CHECK(e.episode_return == batch.episodes[k].episode_return);
    const auto first = record.actions.begin() + static_cast<std::ptrdiff_t>(k) * limit * n;
    CHECK(e.actions == std::vector<int64_t>(first, first + e.length * n));
    return_sum += e.episode_return;
  }
  CHECK(return_sum / 3 == Approx(kept.return_mean));
}

TEST_CASE("evaluation's kept episodes as CSV", "[runner][eval]") {
  runner::EvalEpisode won{2, true, 20.0, {6, 7, 6, 6}};
  runner::EvalEpisode lost{1, false, 1.5, {4, 0}};
  CHECK(runner::played_episodes_csv({won, lost}, 2) ==
        "episode,won,length,return,step,agent,action\n"
        "0,1,2,20,0,0,6\n"
        "0,1,2,20,0,1,7\n"
        "0,1,2,20,1,0,6\n"
        "0,1,2,20,1,1,6\n"
        "1,0,1,1.5,0,0,4\n"
        "1,0,1,1.5,0,1,0\n");
}
