// The world-model parts of UTOPIA: KL balancing and free bits on hand values, the
// two-hot round trip, Gumbel-max latent sampling, imagination shapes, masking and
// termination, and exact resume of a UTOPIA run.
#include <cmath>
#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "modules/agent_head.h"
#include "modules/rssm.h"
#include "modules/two_hot.h"
#include "resume_check.h"
#include "schedule_check.h"
#include "utopia/algos/model_based/imagination.h"
#include "utopia/algos/model_based/model_based.h"
#include "utopia/core/errors.h"
#include "utopia/runner/episode_runner.h"
#include "utopia/runner/load_run.h"

using namespace utopia;

TEST_CASE("KL balancing and free bits on hand values", "[modules][rssm]") {
  modules::RssmOptions o;
  o.groups = 1;
  o.classes = 2;
  o.unimix = 0.0;
  // posterior (0.5, 0.5), prior (0.9, 0.1): KL(q||p) = 0.5 ln(0.5/0.9) + 0.5 ln(0.5/0.1) = 0.510826
  auto q_logits = torch::tensor({0.0f, 0.0f}).view({1, 2}).requires_grad_(true);
  auto p_logits = torch::tensor({std::log(0.9f), std::log(0.1f)}).view({1, 2}).requires_grad_(true);
  auto q = modules::latent_stats(q_logits, o), p = modules::latent_stats(p_logits, o);
  const double kl_hand = 0.5 * std::log(0.5 / 0.9) + 0.5 * std::log(0.5 / 0.1);
  REQUIRE(modules::latent_kl(q, p, false).item<double>() == Approx(kl_hand));
  torch::Tensor kl;
  auto loss = modules::kl_loss(q, p, false, {0.5, 0.1, 0.0}, &kl);
  REQUIRE(kl.item<double>() == Approx(kl_hand));
  REQUIRE(loss.item<double>() == Approx(0.6 * kl_hand));
  // Balancing: the posterior's gradient is 0.1 x dKL/dq, the prior's 0.5 x dKL/dp.
  loss.sum().backward();
  auto q2 = q_logits.detach().clone().requires_grad_(true);
  auto p2 = p_logits.detach().clone().requires_grad_(true);
  modules::latent_kl(modules::latent_stats(q2, o), modules::latent_stats(p2, o), false)
      .sum()
      .backward();
  REQUIRE(torch::allclose(q_logits.grad(), 0.1 * q2.grad(), 1e-6, 1e-7));
  REQUIRE(torch::allclose(p_logits.grad(), 0.5 * p2.grad(), 1e-6, 1e-7));
  // Free bits of 1 nat: below it the loss is the constant 0.6 and no gradient flows.
  auto q3 = q_logits.detach().clone().requires_grad_(true);
  auto free = modules::kl_loss(modules::latent_stats(q3, o),
                               modules::latent_stats(p_logits.detach(), o), false, {0.5, 0.1, 1.0});
  REQUIRE(free.item<double>() == Approx(0.6));
  free.sum().backward();
  REQUIRE(q3.grad().abs().max().item<double>() == 0.0);
}

TEST_CASE("Gaussian KL on hand values", "[modules][rssm]") {
  // KL(N(1, 0.5^2) || N(0, 1)) = 0.5 (0.25 + 1 - 1 - ln 0.25) = 0.8181472
  modules::LatentStats p{torch::tensor({1.0f}), torch::tensor({0.5f})};
  modules::LatentStats q{torch::tensor({0.0f}), torch::tensor({1.0f})};
  REQUIRE(modules::latent_kl(p, q, true).item<double>() == Approx(0.5 * (0.25 - std::log(0.25))));
}

namespace {
// An RSSM of one-dimensional embeddings and actions whose latent is `groups` x `classes`,
// no unimix: its latent functions on hand-made statistics.
modules::RssmOptions latent_only_options(int64_t groups, int64_t classes) {
  modules::RssmOptions o;
  o.embed_dim = 1;
  o.action_dim = 1;
  o.groups = groups;
  o.classes = classes;
  o.unimix = 0.0;
  return o;
}
}  // namespace

TEST_CASE("Gumbel-max categorical samples follow the distribution, straight through",
          "[modules][rssm]") {
  const modules::RssmOptions o = latent_only_options(1, 3);
  modules::Rssm rssm(o);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(1);
  auto logits =
      torch::log(torch::tensor({0.2f, 0.5f, 0.3f})).repeat({20000, 1}).requires_grad_(true);
  auto stats = modules::latent_stats(logits, o);
  auto z = rssm->sample(stats, gen);
  REQUIRE(z.sizes() == torch::IntArrayRef({20000, 3}));
  auto freq = z.detach().mean(0);
  REQUIRE(freq[0].item<double>() == Approx(0.2).margin(0.015));
  REQUIRE(freq[1].item<double>() == Approx(0.5).margin(0.015));
  REQUIRE(torch::allclose(z.detach().sum(1), torch::ones({20000})));
  REQUIRE(((z.detach() > 0.5).sum(1) == 1).all().item<bool>());
  z.select(1, 1).sum().backward();  // straight-through: the gradient of the probabilities
  REQUIRE(logits.grad().abs().sum().item<double>() > 0);
}

TEST_CASE("the latent's mode: each group's most probable class, or the Gaussian's mean",
          "[modules][rssm]") {
  modules::RssmOptions o = latent_only_options(2, 3);
  modules::Rssm rssm(o);
  // Group 0 favours class 1, group 1 class 2.
  auto logits = torch::log(torch::tensor({0.2f, 0.5f, 0.3f, 0.1f, 0.3f, 0.6f})).view({1, 6});
  auto z = rssm->mode(modules::latent_stats(logits, o));
  REQUIRE(torch::equal(z, torch::tensor({0.0f, 1.0f, 0.0f, 0.0f, 0.0f, 1.0f}).view({1, 6})));
  o.gaussian = true;
  modules::Rssm gaussian(o);
  modules::LatentStats stats{torch::tensor({0.5f, -1.0f}), torch::tensor({2.0f, 3.0f})};
  REQUIRE(torch::equal(gaussian->mode(stats), stats.a));
}

TEST_CASE("symlog two-hot encodes onto two bins and decodes back", "[modules][two_hot]") {
  modules::TwoHot two_hot;  // 255 bins over [-20, 20]
  auto y = torch::tensor({-50.0f, -1.0f, 0.0f, 0.3f, 7.0f, 1000.0f});
  auto t = two_hot.encode(y);
  REQUIRE(t.sizes() == torch::IntArrayRef({6, 255}));
  REQUIRE(torch::allclose(t.sum(1), torch::ones({6})));
  REQUIRE(((t > 0).sum(1) <= 2).all().item<bool>());
  REQUIRE(t[2][127].item<float>() == 1.0f);  // symlog(0) = 0 is the middle bin
  // symlog(7) = ln 8 = 2.0794; bins are 40/254 apart: position 140.2 -> bins 140, 141.
  const double position = (std::log(8.0) + 20.0) / (40.0 / 254.0);
  REQUIRE(t[4][141].item<double>() == Approx(position - 140).epsilon(1e-4));
  auto decoded = two_hot.decode(torch::log(t + 1e-12));
  REQUIRE(torch::allclose(decoded, y, 1e-3, 1e-3));
  REQUIRE(modules::symexp(modules::symlog(y)).sub(y).abs().max().item<double>() < 1e-3);
}

namespace {

algos::WorldModel small_world_model() {
  algos::WorldModelConfig c;
  c.deter = 16;
  c.hidden = 16;
  c.groups = 4;
  c.classes = 4;
  c.embed = 16;
  return algos::WorldModel(c, algos::WorldModelShape{2, 5, 3, false});
}

void set_output_bias(torch::nn::Module& module, const std::string& name,
                     const std::vector<float>& bias) {
  torch::NoGradGuard no_grad;
  auto p = module.named_parameters()[name];
  p.copy_(torch::tensor(bias));
}

}  // namespace

TEST_CASE("imagination: shapes, predicted action masks and termination", "[algos][imagination]") {
  torch::manual_seed(2);
  auto wm = small_world_model();
  modules::PolicyNet actor(modules::PolicyNetOptions(5 + 2, 3).hidden(16).recurrent(false));
  auto gen = at::make_generator<at::CPUGeneratorImpl>(4);
  algos::ImaginationStart start;
  start.deter = torch::randn({6, 16});
  start.stoch = torch::zeros({6, 16});
  start.prev_action = torch::zeros({6, 2, 3});
  start.real_return = torch::zeros({6});
  // Action 1 predicted unavailable everywhere, the others available.
  set_output_bias(*wm->named_children()["avail"], "rest.out.bias", {50.0f, -50.0f, 50.0f});
  SECTION("continuing") {
    set_output_bias(*wm->named_children()["cont"], "out.bias", {50.0f});
    auto b = algos::imagine(wm, actor, start, {4, 0.5}, gen);
    REQUIRE(b.features.sizes() == torch::IntArrayRef({6, 5, wm->rssm->feature_dim()}));
    REQUIRE(b.actor_inputs.sizes() == torch::IntArrayRef({6, 4, 2, 7}));
    REQUIRE(b.actions.sizes() == torch::IntArrayRef({6, 4, 2}));
    REQUIRE(b.reward.sizes() == torch::IntArrayRef({6, 4}));
    REQUIRE((b.actions != 1).all().item<bool>());
    REQUIRE(b.unavailable.select(3, 1).all().item<bool>());
    REQUIRE_FALSE(b.unavailable.select(3, 0).any().item<bool>());
    REQUIRE((b.alive == 1).all().item<bool>());
    REQUIRE((b.terminated == 0).all().item<bool>());
    // The agent id is appended to the decoded observation.
    REQUIRE(b.actor_inputs[0][0][1][5].item<float>() == 0.0f);
    REQUIRE(b.actor_inputs[0][0][1][6].item<float>() == 1.0f);
    REQUIRE((b.log_probs <= 0).all().item<bool>());
  }
  SECTION("the previous action in the actor's input") {
    set_output_bias(*wm->named_children()["cont"], "out.bias", {50.0f});
    modules::PolicyNet with_last(
        modules::PolicyNetOptions(5 + 3 + 2, 3).hidden(16).recurrent(false));
    start.prev_action.select(2, 2).fill_(1.0f);  // every agent's last action was 2
    auto b = algos::imagine(wm, with_last, start, {4, 0.5, /*last_action=*/true}, gen);
    REQUIRE(b.actor_inputs.sizes() == torch::IntArrayRef({6, 4, 2, 10}));
    auto last = b.actor_inputs.slice(3, 5, 8);
    REQUIRE(torch::equal(last.select(1, 0), start.prev_action));
    for (int64_t k = 1; k < 4; ++k)
      REQUIRE(torch::equal(
          last.select(1, k),
          torch::nn::functional::one_hot(b.actions.select(1, k - 1), 3).to(torch::kFloat32)));
    REQUIRE(b.actor_inputs[0][2][1][9].item<float>() == 1.0f);  // then the agent id
    REQUIRE(b.actor_inputs[0][2][1][8].item<float>() == 0.0f);
  }
  SECTION("terminating after the first step") {
    set_output_bias(*wm->named_children()["cont"], "out.bias", {-50.0f});
    auto b = algos::imagine(wm, actor, start, {4, 0.5}, gen);
    REQUIRE((b.terminated.select(1, 0) == 1).all().item<bool>());
    REQUIRE((b.alive.select(1, 0) == 1).all().item<bool>());
    REQUIRE((b.alive.slice(1, 1) == 0).all().item<bool>());
  }
}

namespace {
// A UTOPIA `algo` section small enough to train in a test in seconds.
nlohmann::json tiny_utopia_algo(int64_t prefill_steps, double model_updates_per_step,
                                double behaviour_updates_per_step) {
  return {{"name", "utopia"},
          {"prefill_steps", prefill_steps},
          {"model_updates_per_step", model_updates_per_step},
          {"behaviour_updates_per_step", behaviour_updates_per_step},
          {"world_model",
           {{"deter", 16}, {"hidden", 16}, {"groups", 4}, {"classes", 4}, {"embed", 16}}},
          {"diffusion", {{"width", 16}}},
          {"guidance", {{"hidden", 16}}},
          {"behaviour", {{"starts", 32}, {"hidden", 16}}}};
}
}  // namespace

TEST_CASE("a saved run's readers may set only how the policy acts", "[runner][utopia]") {
  auto config = test::small_qmix_config(150, 1);
  config["algo"] = tiny_utopia_algo(60, 0.05, 0.05);
  const std::string dir = test::fresh_dir("utopia_acting_set");
  runner::TrainerOptions quiet;
  quiet.quiet = true;
  REQUIRE(runner::train(runner::parse_experiment(config, "acting_set"), dir, quiet).finished);
  const auto greedy_noise = [](const runner::LoadedRun& run) {
    return dynamic_cast<const algos::ModelBased&>(*run.algorithm).options().behaviour.greedy_noise;
  };
  const runner::LoadedRun as_trained = runner::load_run(dir);
  REQUIRE(greedy_noise(as_trained) == algos::PurifyNoise::sampled);
  const runner::LoadedRun noise_free =
      runner::load_run(dir, "latest", {"algo.behaviour.greedy_noise=none"});
  REQUIRE(greedy_noise(noise_free) == algos::PurifyNoise::none);
  REQUIRE(noise_free.algorithm->parameter_snapshot() == as_trained.algorithm->parameter_snapshot());
  // A key of what the policy learned is refused before anything is built, naming it.
  REQUIRE_THROWS_WITH(runner::load_run(dir, "latest", {"algo.world_model.lr=0.5"}),
                      Catch::Contains("algo.world_model.lr is part of what the saved policy") &&
                          Catch::Contains("algo.behaviour.greedy_noise"));
  REQUIRE_THROWS_AS(runner::load_run(dir, "latest", {"algo.world_model.lr=0.5"}), UserError);
}

TEST_CASE("behaviour.greedy_weights: the average changes greedy acting only", "[runner][utopia]") {
  // Two runs that differ only in the weights greedy evaluation uses: every training number
  // and parameter is the same; the evaluations may differ.
  std::vector<std::vector<MetricRow>> rows;
  std::vector<std::vector<float>> parameters;
  for (const char* weights : {"current", "average"}) {
    auto config = test::small_qmix_config(400, 1);
    config["algo"] = tiny_utopia_algo(60, 0.05, 0.05);
    config["algo"]["behaviour"]["greedy_weights"] = weights;
    config["algo"]["behaviour"]["greedy_average_half_life"] = 30;
    const std::string dir = test::fresh_dir(std::string("greedy_weights_") + weights);
    runner::TrainerOptions quiet;
    quiet.quiet = true;
    REQUIRE(runner::train(runner::parse_experiment(config, "greedy_weights"), dir, quiet).finished);
    rows.push_back(read_metrics_jsonl(dir + "/metrics.jsonl"));
    parameters.push_back(runner::load_run(dir).algorithm->parameter_snapshot());
    // eval may switch the saved run's greedy weights either way.
    const auto switched =
        runner::load_run(dir, "latest",
                         {std::string("algo.behaviour.greedy_weights=") +
                          (std::string(weights) == "current" ? "average" : "current")});
    REQUIRE(switched.algorithm->parameter_snapshot() == parameters.back());
  }
  REQUIRE(parameters[0] == parameters[1]);
  REQUIRE(rows[0].size() == rows[1].size());
  REQUIRE(rows[0].size() >= 4);
  for (size_t i = 0; i < rows[0].size(); ++i)
    for (const auto& [key, value] : rows[0][i])
      if (key.rfind("eval/", 0) != 0 && key.rfind("time/", 0) != 0 && key != "wall_seconds" &&
          key != "charts/SPS") {
        INFO("row " << i << " key " << key);
        REQUIRE(rows[1][i].count(key) == 1);
        const double other = rows[1][i].at(key);
        REQUIRE((other == value || (std::isnan(other) && std::isnan(value))));
      }
}

TEST_CASE("UTOPIA: a run stopped at N and resumed to 2N equals the uninterrupted run",
          "[runner][resume][utopia]") {
  for (const char* purifier :
       {"guided_diffusion", "guided_diffusion+h", "guided_diffusion+h+chunks",
        "guided_diffusion+real", "guided_diffusion+average", "shared_encoder", "vae_shared",
        "identity", "diffusion"}) {
    INFO("purifier " << purifier);
    const bool average = std::string(purifier) == "guided_diffusion+average";
    const bool with_h = std::string(purifier).rfind("guided_diffusion+h", 0) == 0;
    const bool chunks = std::string(purifier) == "guided_diffusion+h+chunks";
    const bool real = std::string(purifier) == "guided_diffusion+real";
    auto config = test::small_qmix_config(400, 2);
    config["algo"] = {{"name", "utopia"},
                      {"purifier", with_h || real || average ? "guided_diffusion" : purifier},
                      {"prefill_steps", 60},
                      {"model_updates_per_step", 0.05},
                      {"behaviour_updates_per_step", 0.05},
                      {"world_model",
                       {{"deter", 16},
                        {"hidden", 16},
                        {"groups", 4},
                        {"classes", 4},
                        {"embed", 16},
                        {"sequence_length", chunks ? 3 : 0}}},
                      {"diffusion", {{"width", 16}, {"condition_on_global", with_h}}},
                      {"guidance", {{"hidden", 16}}},
                      {"behaviour", {{"starts", 32}, {"hidden", 16}}}};
    if (chunks) {  // and the scheduled entropy, the decoded actor input and the return
                   // scale, whose moving spread the checkpoint holds
      config["algo"]["behaviour"]["entropy_schedule"] = "linear";
      config["algo"]["behaviour"]["entropy_decay_env_steps"] = 300;
      config["algo"]["behaviour"]["actor_input"] = "decoded";
      config["algo"]["behaviour"]["advantage_scale"] = "return_range";
      // and the split tested with sampled drops, whose gates draw from the update generator,
      // on held-out episodes, its predictors trained on its drops
      config["algo"]["guidance"]["split_drop"] = "sample";
      config["algo"]["guidance"]["split_test"] = "held_out";
      config["algo"]["guidance"]["predictor_drop"] = "split";
      config["algo"]["guidance"]["drop_floor"] = 0.1;
    }
    if (real) {  // the update on real episodes every 3 (some pending at the stop), which
                 // a KL target can stop early
      config["algo"]["behaviour"]["real_episodes"] = 3;
      config["algo"]["behaviour"]["real_epochs"] = 4;
      config["algo"]["behaviour"]["real_ratio"] = "proximal";
      config["algo"]["behaviour"]["real_target_kl"] = 1e-9;
      // and the learning rates' linear decay, which both updates follow
      config["algo"]["behaviour"]["lr_schedule"] = "linear";
      config["algo"]["behaviour"]["lr_decay_env_steps"] = 350;
      // and every 3rd batch played greedily, whose count the checkpoint holds
      config["algo"]["behaviour"]["greedy_episodes_every"] = 3;
      // and the actor's last action in its input, acting's and the real update's
      config["algo"]["behaviour"]["actor_last_action"] = true;
      // and imagination and the world model ending at 250 env steps: the resumed run
      // crosses the end, and the real update trains on past it
      config["algo"]["behaviour_updates_until"] = 250;
      config["algo"]["model_updates_until"] = 250;
      // with fine-tuning settings of its own past it: no KL target, 2 epochs, half the rate
      config["algo"]["fine_tune"] = {{"real_epochs", 2}, {"real_target_kl", 0}, {"lr_scale", 0.5}};
    }
    if (average) {  // greedy evaluation with the moving average, which the checkpoint holds
      config["algo"]["behaviour"]["greedy_weights"] = "average";
      config["algo"]["behaviour"]["greedy_average_half_life"] = 50;
    }
    auto x = runner::parse_experiment(config, "utopia_resume");
    auto c = test::compare_resume(x, "utopia_resume", 200);
    if (real) {
      int64_t log_points = 0;   // of the 4, those past the prefill
      double fewest_steps = 4;  // mean real-update steps of a log point
      for (const auto& row : c.full_rows) {
        log_points += row.count("real/policy_loss");
        const double steps = row.at("real/gradient_steps");
        if (!std::isnan(steps)) fewest_steps = std::min(fewest_steps, steps);
        REQUIRE((std::isnan(steps) || steps >= 1));
      }
      REQUIRE(log_points >= 3);
      REQUIRE(fewest_steps < 4);  // the target stopped updates
      // The last log point's interval (300-400) is past the end: real updates only.
      const MetricRow& last = c.full_rows.back();
      REQUIRE(std::isnan(last.at("world_model/loss")));
      REQUIRE(std::isnan(last.at("losses/policy_loss")));
      REQUIRE_FALSE(std::isnan(last.at("real/policy_loss")));
      REQUIRE(std::isnan(last.at("real/gradient_steps")));  // fine_tune has no KL target
      // The learning rates' decay (the default behaviour.lr is 5e-4).
      REQUIRE(test::check_linear_lr_rows(c.full_rows, "behaviour/actor_lr", 5e-4, 350) >= 3);
    }
    REQUIRE(c.full_finished);
    REQUIRE(c.stopped_early);
    REQUIRE(c.stopped_mid_batch);  // the stop came inside the updates of the batch past 200
    REQUIRE(c.resumed_finished);
    REQUIRE(c.full_rows.size() >= 3);
    REQUIRE(c.full_rows.back().count("world_model/loss"));
    REQUIRE(test::same_rows(c.full_rows, c.resumed_rows));
    REQUIRE(c.full_parameters.size() > 1000);
    REQUIRE(c.full_parameters == c.resumed_parameters);
  }
}

TEST_CASE("UTOPIA: a train() call interrupted between its updates makes the rest after a reload",
          "[algos][resume][utopia]") {
  auto config = test::small_qmix_config(400, 1);
  config["algo"] = tiny_utopia_algo(40, 0.5, 0.25);  // rounds of several updates per batch
  const auto x = runner::parse_experiment(config, "interrupted_plan");
  const auto spec = x.make_env()->spec();
  // Two learners fed the same episodes: one trains each batch whole, the other is
  // interrupted, saved, and reloaded into a third that makes the rest.
  const auto make = [&] {
    torch::manual_seed(5);  // initial parameters come from the global generator
    return x.make_algorithm(spec, 7);
  };
  auto whole = make(), cut = make();
  REQUIRE(whole->parameter_snapshot() == cut->parameter_snapshot());
  runner::EpisodeRunner runner_whole(x.make_env, 1, 3), runner_cut(x.make_env, 1, 3);
  const auto timeless = [](std::vector<MetricRow> rows) {
    for (auto& row : rows)
      for (auto it = row.begin(); it != row.end();)
        it = it->first.rfind("time/", 0) == 0 ? row.erase(it) : std::next(it);
    return rows;
  };
  int64_t steps = 0;
  std::vector<MetricRow> rows_whole, rows_cut;
  while (rows_whole.size() < 8) {  // past the prefill, to a batch with several rounds
    data::EpisodeBatch a, b;
    const int64_t taken = runner_whole.run(*whole, steps, true, &a).env_steps;
    REQUIRE(runner_cut.run(*cut, steps, true, &b).env_steps == taken);
    steps += taken;
    whole->observe(a);
    cut->observe(b);
    rows_whole = whole->train(steps, 0);
    if (rows_whole.size() < 8) REQUIRE(timeless(cut->train(steps, 0)) == timeless(rows_whole));
  }
  // The same batch on the other learner, interrupted before its third round.
  int asked = 0;
  cut->set_interrupt([&asked] { return ++asked == 3; });
  rows_cut = cut->train(steps, 0);
  REQUIRE(cut->updates_pending());
  REQUIRE(rows_cut.size() < rows_whole.size());
  REQUIRE_FALSE(whole->updates_pending());

  std::stringstream saved;
  {
    torch::serialize::OutputArchive archive;
    cut->save(archive);
    archive.save_to(saved);
  }
  auto reloaded = x.make_algorithm(spec, 99);  // its own seed: everything comes from the file
  {
    torch::serialize::InputArchive archive;
    archive.load_from(saved);
    reloaded->load(archive);
  }
  REQUIRE(reloaded->updates_pending());
  for (const MetricRow& row : reloaded->train(steps, 0)) rows_cut.push_back(row);
  REQUIRE_FALSE(reloaded->updates_pending());
  REQUIRE(timeless(rows_cut) == timeless(rows_whole));
  REQUIRE(reloaded->parameter_snapshot() == whole->parameter_snapshot());
  // Nothing more to make at the same clock.
  REQUIRE(reloaded->train(steps, 0).empty());

  // A stop inside the last batch's updates: the budget is spent, yet the run is not done,
  // and its resume ends as the uninterrupted run.
  auto c = test::compare_resume(x, "interrupted_last_batch", x.train.env_steps);
  REQUIRE(c.full_finished);
  REQUIRE(c.stopped_early);
  REQUIRE(c.stopped_mid_batch);
  REQUIRE(c.resumed_finished);
  REQUIRE(test::same_rows(c.full_rows, c.resumed_rows));
  REQUIRE(c.full_parameters == c.resumed_parameters);
}

TEST_CASE("UTOPIA: the update on real episodes starts from the acting policy's probabilities",
          "[algos][utopia][real_episodes]") {
  auto config = test::small_qmix_config(400, 2);
  config["algo"] = tiny_utopia_algo(0, 0.0, 0.0);  // no imagination: the actor changes only here
  config["algo"]["behaviour"]["real_episodes"] = 2;
  config["algo"]["behaviour"]["real_epochs"] = 1;
  const auto x = runner::parse_experiment(config, "real_update");
  const auto spec = x.make_env()->spec();
  auto learner = x.make_algorithm(spec, 7);
  runner::EpisodeRunner runner(x.make_env, 2, 3);
  int64_t steps = 0;
  std::vector<MetricRow> updates;
  for (int batch = 0; batch < 3; ++batch) {
    data::EpisodeBatch episodes;
    steps += runner.run(*learner, steps, true, &episodes).env_steps;
    learner->observe(episodes);
    for (const MetricRow& row : learner->train(steps, 0))
      if (row.count("real/policy_loss")) updates.push_back(row);
  }
  // Each batch brings 2 episodes: one update per batch, on those 2.
  REQUIRE(updates.size() == 3);
  for (const MetricRow& row : updates) {
    REQUIRE(row.at("real/episodes") == 2);
    // Nothing moved the actor between acting and the update: the inputs and
    // log-probabilities acting recorded are those the update recomputes (up to rounding),
    // and its one gradient step starts at a ratio of 1.
    REQUIRE(std::abs(row.at("real/acting_drift")) < 1e-6);
    REQUIRE(std::abs(row.at("real/approx_kl")) < 1e-6);
    REQUIRE(row.at("real/clipfrac") == 0);
    REQUIRE(row.at("real/entropy") > 0.1);
  }
  // The update changed the actor between batches, and the later batches' records are
  // still the acting policy's (not the first one's).
  REQUIRE(updates[2].at("real/policy_loss") != updates[0].at("real/policy_loss"));
  // Off, the learner logs no real/ columns.
  config["algo"]["behaviour"]["real_episodes"] = 0;
  REQUIRE(
      runner::parse_experiment(config, "real_update_off").make_algorithm(spec, 7)->metric_names() !=
      learner->metric_names());
}

TEST_CASE("AgentHead equals a first layer on [features, agent input] per agent",
          "[modules][world_model]") {
  torch::manual_seed(4);
  modules::AgentHead head(modules::AgentHeadOptions(6, 3, 2).hidden(8).layers(2));
  auto features = torch::randn({5, 6}), agent = torch::randn({5, 4, 3});
  auto out = head->forward(features, agent);
  REQUIRE(out.sizes() == torch::IntArrayRef({5, 4, 2}));
  auto p = head->named_parameters();
  auto w = torch::cat({p["from_features.weight"], p["from_agent.weight"]}, 1);  // [8, 9]
  auto joint = torch::cat({features.unsqueeze(1).expand({5, 4, 6}), agent}, 2);
  auto first = torch::nn::functional::linear(joint, w, p["from_features.bias"]);
  auto h = torch::silu(torch::layer_norm(first, {8}, p["norm.weight"], p["norm.bias"]));
  auto rest = head->named_children()["rest"];
  auto expected = rest->as<modules::Mlp>()->forward(h);
  REQUIRE(torch::allclose(out, expected, 1e-5, 1e-6));
}
