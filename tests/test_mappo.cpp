// MAPPO's pieces on hand-computed values: GAE, the PPO losses, ValueNorm and PopArt,
// dead-agent masks, data chunking, the learning-rate schedule; and exact resume of a
// MAPPO run.
#include <cmath>
#include <filesystem>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "modules/policy_net.h"
#include "modules/value_normalizer.h"
#include "resume_check.h"
#include "schedule_check.h"
#include "utopia/algos/mappo/chunking.h"
#include "utopia/algos/mappo/mappo.h"
#include "utopia/algos/ppo/gae.h"
#include "utopia/algos/ppo/masks.h"
#include "utopia/algos/ppo/ppo_loss.h"
#include "utopia/algos/ppo/ppo_options.h"
#include "utopia/algos/ppo/ppo_update.h"
#include "utopia/algos/ppo/return_scale.h"
#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"
#include "utopia/core/metrics.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/trainer.h"

using namespace utopia;
namespace fs = std::filesystem;

TEST_CASE("GAE matches hand-worked episodes: termination, time limit, padding", "[algos][mappo]") {
  auto rewards = torch::tensor({{1.0f, 2.0f, 3.0f}, {1.0f, 1.0f, 1.0f}, {1.0f, 1.0f, 0.0f}});
  auto terminated = torch::tensor({{0.0f, 0.0f, 1.0f}, {0.0f, 0.0f, 0.0f}, {0.0f, 1.0f, 0.0f}});
  auto filled = torch::tensor({{1.0f, 1.0f, 1.0f}, {1.0f, 1.0f, 1.0f}, {1.0f, 1.0f, 0.0f}});
  auto values = torch::tensor(
      {{10.0f, 20.0f, 30.0f, 40.0f}, {1.0f, 2.0f, 3.0f, 4.0f}, {5.0f, 6.0f, 7.0f, 8.0f}});
  auto a = algos::gae_advantages(rewards, terminated, filled, values, 0.9, 0.5);
  // ep 0: d2 = 3 - 30 = -27; d1 = 2 + 27 - 20 = 9, A1 = 9 - .45*27 = -3.15; A0 = 9 - .45*3.15
  // ep 1 (cut by the limit, bootstraps 4): 1.6; 1.7 + .45*1.6; 1.8 + .45*2.42
  // ep 2: padding 0; d1 = 1 - 6 = -5; d0 = 1 + 5.4 - 5 = 1.4, A0 = 1.4 - .45*5
  const float expected[3][3] = {
      {7.5825f, -3.15f, -27.0f}, {2.889f, 2.42f, 1.6f}, {-0.85f, -5.0f, 0.0f}};
  for (int b = 0; b < 3; ++b)
    for (int t = 0; t < 3; ++t)
      REQUIRE(a[b][t].item<float>() == Approx(expected[b][t]).margin(1e-5));
}

TEST_CASE("PPO losses on a fixed batch equal the hand-computed values", "[algos][mappo]") {
  algos::PpoLossInput in;
  // Two live entries and one masked out with values that would dominate if counted.
  in.log_probs = torch::log(torch::tensor({0.5f, 0.2f, 0.9f}));
  in.old_log_probs = torch::log(torch::tensor({0.4f, 0.4f, 0.01f}));
  in.advantages = torch::tensor({1.0f, -1.0f, 100.0f});
  in.entropy = torch::tensor({0.3f, 0.5f, 9.0f});
  in.policy_mask = torch::tensor({1.0f, 1.0f, 0.0f});
  in.values = torch::tensor({1.0f, 3.0f, 50.0f});
  in.old_values = torch::tensor({0.5f, 0.5f, 0.0f});
  in.returns = torch::tensor({2.0f, 0.0f, -50.0f});
  in.value_mask = in.policy_mask;
  auto l = algos::ppo_losses(in, {0.2, 0.2, 1.0});
  // ratios 1.25, 0.5: min(1.25, 1.2) * 1 = 1.2; min(-0.5, -0.8) = -0.8 -> -(1.2 - 0.8)/2
  REQUIRE(l.policy.item<float>() == Approx(-0.2f));
  REQUIRE(l.entropy.item<float>() == Approx(0.4f));
  // huber(1) = .5 vs clipped (V_old + .2 = .7) huber(1.3) = .8 -> .8; huber(-3) = 2.5 vs huber(-.7)
  // = .245 -> 2.5
  REQUIRE(l.value.item<float>() == Approx((0.8f + 2.5f) / 2));
  REQUIRE(l.approx_kl == Approx(((0.25 - std::log(1.25)) + (-0.5 - std::log(0.5))) / 2));
  REQUIRE(l.clipfrac == Approx(1.0));
  REQUIRE(algos::huber(torch::tensor({0.5f, -2.0f}), 1.0)[1].item<float>() == Approx(1.5f));
  REQUIRE(algos::huber(torch::tensor({-2.0f}), 0.0)[0].item<float>() == Approx(2.0f));
}

TEST_CASE("ValueNorm tracks debiased running moments and inverts", "[modules][mappo]") {
  modules::ValueNormalizer norm(modules::ValueNormalizerOptions{0.5, 1e-5});
  norm->update(torch::tensor({1.0f, 2.0f, 3.0f, 100.0f}), torch::tensor({1.0f, 1.0f, 1.0f, 0.0f}));
  // mean 2 (debiased), E[x^2] = 14/3, var = 2/3
  REQUIRE(norm->mean() == Approx(2.0));
  REQUIRE(norm->stddev() == Approx(std::sqrt(2.0 / 3.0)));
  auto x = torch::tensor({3.0f, -1.0f});
  REQUIRE(norm->normalize(x)[0].item<float>() == Approx(1.0 / std::sqrt(2.0 / 3.0)));
  REQUIRE(torch::allclose(norm->denormalize(norm->normalize(x)), x, 1e-5, 1e-6));
}

TEST_CASE("PopArt's rescale keeps the denormalised outputs", "[modules][mappo]") {
  torch::manual_seed(3);
  torch::nn::Linear layer(1, 1);
  {
    torch::NoGradGuard no_grad;
    layer->weight.fill_(2.0f);
    layer->bias.fill_(1.0f);
  }
  // stats (0, 1) -> (1, 2): W' = 2 * 1/2 = 1, b' = (1 * 1 + 0 - 1) / 2 = 0
  modules::popart_rescale(layer, 0.0, 1.0, 1.0, 2.0);
  REQUIRE(layer->weight.item<float>() == Approx(1.0f));
  REQUIRE(layer->bias.item<float>() == Approx(0.0f));
  // x = 3: before 1 * (2 * 3 + 1) + 0 = 7; after 2 * (1 * 3 + 0) + 1 = 7
  REQUIRE(2.0f * layer->forward(torch::tensor({{3.0f}})).item<float>() + 1.0f == Approx(7.0f));

  torch::nn::Linear wide(5, 3);
  auto x = torch::randn({4, 5});
  auto before = wide->forward(x).detach() * 0.7 + 2.5;
  modules::popart_rescale(wide, 2.5, 0.7, -1.0, 3.0);
  REQUIRE(torch::allclose(wide->forward(x) * 3.0 - 1.0, before, 1e-5, 1e-5));
}

TEST_CASE("chunks: layout, initial states, and the same outputs as whole sequences",
          "[algos][mappo]") {
  // One row of 5 steps in chunks of 2: [1 2] [3 4] [5 pad]
  auto row = torch::arange(1, 6, torch::kFloat32).view({1, 5});
  auto chunks = algos::to_chunks(row, 2);
  REQUIRE(chunks.sizes() == std::vector<int64_t>{3, 2});
  const float expected[3][2] = {{1, 2}, {3, 4}, {5, 0}};
  for (int c = 0; c < 3; ++c)
    for (int t = 0; t < 2; ++t) REQUIRE(chunks[c][t].item<float>() == expected[c][t]);
  // States after steps 1..5 are 1..5: chunks start from 0, the state after step 2, after 4.
  auto starts = algos::chunk_initial_states(row.unsqueeze(2), 2);
  REQUIRE(starts.sizes() == std::vector<int64_t>{1, 3, 1});
  REQUIRE(starts[0][0][0].item<float>() == 0.0f);
  REQUIRE(starts[0][1][0].item<float>() == 2.0f);
  REQUIRE(starts[0][2][0].item<float>() == 4.0f);
  REQUIRE(algos::chunk_count(6, 3) == 2);
  REQUIRE(algos::chunk_count(7, 3) == 3);

  // A GRU run chunk by chunk from those starts gives the whole sequence's outputs.
  torch::manual_seed(5);
  modules::PolicyNet net(modules::PolicyNetOptions(4, 6).hidden(8).output_gain(1.0));
  auto inputs = torch::randn({3, 7, 4});
  torch::NoGradGuard no_grad;
  auto [whole, states] = net->forward_with_states(inputs, net->initial_state(3));
  auto whole_again = std::get<0>(net->forward(inputs, net->initial_state(3)));
  REQUIRE(torch::allclose(whole, whole_again));
  auto chunked = std::get<0>(
      net->forward(algos::to_chunks(inputs, 3), algos::chunk_initial_states(states, 3)));
  REQUIRE(chunked.sizes() == std::vector<int64_t>{9, 3, 6});
  auto rejoined = chunked.view({3, 9, 6}).slice(1, 0, 7);
  REQUIRE(torch::allclose(rejoined, whole, 1e-5, 1e-6));
}

TEST_CASE("MAPPO options: PopArt needs ValueNorm, a linear schedule needs its length",
          "[algos][mappo]") {
  auto config = test::small_qmix_config(200, 1);
  config["algo"] = {{"name", "mappo"}, {"popart", true}, {"value_norm", false}};
  REQUIRE_THROWS_WITH(runner::parse_experiment(config, "x"),
                      Catch::Contains("algo.popart") && Catch::Contains("value_norm: true"));
  config["algo"] = {{"name", "mappo"}, {"lr_schedule", "linear"}};
  REQUIRE_THROWS_WITH(runner::parse_experiment(config, "x"),
                      Catch::Contains("algo.lr_decay_env_steps") && Catch::Contains("required"));
  config["algo"] = {{"name", "mappo"}, {"critic_input", "obs"}};
  REQUIRE_THROWS_AS(runner::parse_experiment(config, "x"), ConfigError);
  config["algo"] = {{"name", "mappo"}, {"entropy_schedule", "linear"}};
  REQUIRE_THROWS_WITH(
      runner::parse_experiment(config, "x"),
      Catch::Contains("algo.entropy_decay_env_steps") && Catch::Contains("required"));
  config["algo"] = {{"name", "utopia"}, {"behaviour", {{"lr_schedule", "linear"}}}};
  REQUIRE_THROWS_WITH(
      runner::parse_experiment(config, "x"),
      Catch::Contains("algo.behaviour.lr_decay_env_steps") && Catch::Contains("required"));
  config["algo"] = {{"name", "utopia"}, {"behaviour", {{"entropy_schedule", "cosine"}}}};
  REQUIRE_THROWS_WITH(runner::parse_experiment(config, "x"),
                      Catch::Contains("algo.behaviour.entropy_schedule"));
}

TEST_CASE("the linear schedules (entropy, learning rate) on hand values", "[algos][ppo]") {
  algos::PpoOptions o;
  o.entropy_coef = 0.03;
  REQUIRE(algos::entropy_coef_at(o, 500) == 0.03);  // constant
  o.entropy_schedule = algos::EntropySchedule::linear;
  o.entropy_final = 0.01;
  o.entropy_decay_env_steps = 400;
  REQUIRE(algos::entropy_coef_at(o, 0) == Approx(0.03));
  REQUIRE(algos::entropy_coef_at(o, 100) == Approx(0.025));  // a quarter of the way
  REQUIRE(algos::entropy_coef_at(o, 400) == Approx(0.01));
  REQUIRE(algos::entropy_coef_at(o, 10000) == Approx(0.01));  // flat after the end
  REQUIRE(algos::ppo_step_options(o, 200).entropy_coef == Approx(0.02));
  // To 0, the schedule is MAPPO's learning-rate decay lr * (1 - e / end) to the bit.
  REQUIRE(algos::linear_schedule(1e-3, 0.0, 200, 800) == 1e-3 * (1.0 - 200.0 / 800.0));
  REQUIRE(algos::linear_schedule(1e-3, 0.0, 900, 800) == 0.0);
  // The learning rates' factor: 1 when constant, 1 - e / end to 0 when linear.
  REQUIRE(algos::lr_factor_at(o, 300) == 1.0);
  o.lr_schedule = algos::LrSchedule::linear;
  o.lr_decay_env_steps = 800;
  REQUIRE(algos::lr_factor_at(o, 200) == 0.75);
  REQUIRE(algos::lr_factor_at(o, 800) == 0.0);
  REQUIRE(algos::lr_factor_at(o, 1200) == 0.0);
  REQUIRE(5e-4 * algos::lr_factor_at(o, 200) == algos::linear_schedule(5e-4, 0.0, 200, 800));
}

TEST_CASE("the return scale: a moving 5-95 percentile spread, never below 1", "[algos][ppo]") {
  // The returns 0..100 where the mask is 1, and 1e6 where it is 0 (never counted).
  auto returns = torch::cat({torch::arange(101, torch::kFloat32), torch::full({19}, 1e6)});
  auto mask = torch::cat({torch::ones({101}), torch::zeros({19})});
  // Linear interpolation: the 5th percentile of 0..100 is 5, the 95th 95.
  REQUIRE(algos::masked_percentile_range(returns, mask, 0.05, 0.95) == Approx(90.0));
  REQUIRE(algos::masked_percentile_range(returns, torch::zeros({120}), 0.05, 0.95) == 0.0);

  algos::ReturnScale scale;
  REQUIRE(scale.range() == -1.0);
  REQUIRE(scale.divisor() == 1.0);
  scale.update(returns.view({4, 30}), mask.view({4, 30}));  // the first batch sets S
  REQUIRE(scale.range() == Approx(90.0));
  REQUIRE(scale.divisor() == Approx(90.0));
  scale.update(torch::full({8}, 3.0f), torch::ones({8}));  // spread 0: S = 0.99 * 90
  REQUIRE(scale.range() == Approx(89.1));

  algos::ReturnScale small;
  small.update(torch::tensor({0.0f, 0.5f}), torch::ones({2}));  // 0.475 - 0.025
  REQUIRE(small.range() == Approx(0.45));
  REQUIRE(small.divisor() == 1.0);
}

TEST_CASE("the advantages' standardisation and its floor on the spread", "[algos][ppo]") {
  // 1, 2, 3 where the mask is 1 (mean 2, std sqrt(2/3)); the masked 100 is never counted.
  auto x = torch::tensor({1.0f, 2.0f, 3.0f, 100.0f});
  auto mask = torch::tensor({1.0f, 1.0f, 1.0f, 0.0f});
  const double std = std::sqrt(2.0 / 3.0);
  auto plain = algos::masked_normalize(x, mask);
  REQUIRE(plain[0].item<float>() == Approx(-1.0 / (std + 1e-5)));
  REQUIRE(plain[2].item<float>() == Approx(1.0 / (std + 1e-5)));
  // A floor below the spread changes nothing; above it, the batch keeps its own scale.
  REQUIRE(torch::equal(algos::masked_normalize(x, mask, nullptr, 0.5), plain));
  auto floored = algos::masked_normalize(x, mask, nullptr, 2.0);
  REQUIRE(floored[0].item<float>() == Approx(-1.0 / (2.0 + 1e-5)));
  REQUIRE(floored[1].item<float>() == Approx(0.0).margin(1e-7));
  REQUIRE(floored[2].item<float>() == Approx(1.0 / (2.0 + 1e-5)));
}

TEST_CASE("PPO's target_kl stops the update before the step that would pass it", "[algos][ppo]") {
  // A fixed batch of 12 one-agent steps, old log-probabilities those of the starting
  // policy (the first step's KL is exactly 0), a large learning rate so the KL grows.
  torch::manual_seed(3);
  auto make = [](int64_t out) {
    return modules::PolicyNet(
        modules::PolicyNetOptions(4, out).hidden(8).recurrent(false).output_gain(1.0));
  };
  algos::PpoData d;
  d.actor_inputs = torch::randn({12, 1, 4});
  d.unavailable = torch::zeros({12, 1, 3}, torch::kBool);
  d.actions = torch::randint(0, 3, {12, 1}, torch::kInt64);
  d.advantages = torch::randn({12, 1});
  d.policy_mask = torch::ones({12, 1});
  d.critic_inputs = d.actor_inputs;
  d.returns = torch::randn({12, 1});
  d.value_mask = d.policy_mask;
  auto actor0 = make(3), critic0 = make(1);
  {
    torch::NoGradGuard no_grad;
    d.old_log_probs =
        algos::masked_log_softmax(std::get<0>(actor0->forward(d.actor_inputs, {})), d.unavailable)
            .gather(-1, d.actions.unsqueeze(-1))
            .squeeze(-1);
    d.old_values = std::get<0>(critic0->forward(d.critic_inputs, {})).squeeze(-1);
  }
  auto whole_batch = [](int64_t) { return std::vector<torch::Tensor>{torch::arange(12)}; };
  // A learner starting at actor0 and critic0, with its own optimizers.
  struct Learner {
    modules::PolicyNet actor, critic;
    torch::optim::Adam actor_opt, critic_opt;
    Learner(const modules::PolicyNet& a, const modules::PolicyNet& c)
        : actor(a->options()),
          critic(c->options()),
          actor_opt(actor->parameters(), torch::optim::AdamOptions(0.05)),
          critic_opt(critic->parameters(), torch::optim::AdamOptions(0.05)) {
      torch::NoGradGuard no_grad;
      for (auto [to, from] : {std::pair{actor, a}, std::pair{critic, c}})
        for (size_t i = 0; i < to->parameters().size(); ++i)
          to->parameters()[i].copy_(from->parameters()[i]);
    }
    MetricRow update(const algos::PpoData& d, int64_t epochs, double target_kl,
                     const algos::MiniBatchPlan& plan) {
      algos::PpoUpdateOptions o;
      o.epochs = epochs;
      o.step.entropy_coef = 0;
      o.target_kl = target_kl;
      return algos::ppo_update(d, actor, actor_opt, critic, critic_opt, o, plan);
    }
    bool same_weights(const Learner& other) const {
      auto a = actor->parameters(), b = other.actor->parameters();
      auto c = critic->parameters(), e = other.critic->parameters();
      a.insert(a.end(), c.begin(), c.end());
      b.insert(b.end(), e.begin(), e.end());
      for (size_t i = 0; i < a.size(); ++i)
        if (!torch::equal(a[i], b[i])) return false;
      return true;
    }
  };
  // The reference: 20 updates of one step each (one Adam state throughout), the KL each
  // step started from.
  std::vector<double> kl_before;
  Learner reference(actor0, critic0);
  for (int step = 0; step < 20; ++step)
    kl_before.push_back(reference.update(d, 1, 0, whole_batch)["losses/approx_kl"]);
  REQUIRE(kl_before[0] == 0.0);
  // A target between the KLs before steps 4 and 5 (a rising run of them there): four steps.
  REQUIRE(kl_before[3] < kl_before[4]);
  const double target = 0.5 * (kl_before[3] + kl_before[4]);
  for (int k = 0; k < 4; ++k) REQUIRE(kl_before[k] <= target);
  Learner stopped(actor0, critic0), four(actor0, critic0);
  const MetricRow m = stopped.update(d, 20, target, whole_batch);
  REQUIRE(m.at("losses/gradient_steps") == 4.0);
  REQUIRE(m.at("losses/approx_kl") ==
          Approx((kl_before[0] + kl_before[1] + kl_before[2] + kl_before[3]) / 4));
  // Its networks are those of four plain steps.
  REQUIRE(four.update(d, 4, 0, whole_batch).count("losses/gradient_steps") == 0);
  REQUIRE(stopped.same_weights(four));
  // A target the KL never reaches changes nothing but the extra column.
  Learner full(actor0, critic0), loose(actor0, critic0);
  full.update(d, 20, 0, whole_batch);
  REQUIRE(loose.update(d, 20, 1e9, whole_batch).at("losses/gradient_steps") == 20.0);
  REQUIRE(loose.same_weights(full));
  REQUIRE(full.same_weights(reference));
}

TEST_CASE("MAPPO's agent-specific critic sees the state and the agent's observation",
          "[algos][mappo]") {
  auto config = test::small_qmix_config(200, 1);
  config["algo"] = {{"name", "mappo"}, {"hidden", 16}};
  auto state_only = runner::parse_experiment(config, "x");
  config["algo"]["critic_input"] = "agent_specific";
  auto agent_specific = runner::parse_experiment(config, "x");
  auto env = state_only.make_env();
  const int64_t obs_dim = env->spec().obs_dim;
  auto a = state_only.make_algorithm(env->spec(), 0)->parameter_snapshot();
  auto b = agent_specific.make_algorithm(env->spec(), 0)->parameter_snapshot();
  // The critic's input grows by obs_dim: its LayerNorm (weight and bias) and its first layer.
  REQUIRE(static_cast<int64_t>(b.size() - a.size()) == obs_dim * (2 + 16));
}

TEST_CASE("MAPPO's linear schedule lowers both learning rates to 0 at its end", "[algos][mappo]") {
  auto config = test::small_qmix_config(1000, 1);
  config["env"] = {{"name", "tiger_trap"}};
  config["algo"] = {{"name", "mappo"},         {"hidden", 16},
                    {"ppo_epochs", 1},         {"lr", 1e-3},
                    {"lr_schedule", "linear"}, {"lr_decay_env_steps", 800}};
  auto x = runner::parse_experiment(config, "mappo_lr");
  const std::string dir = test::fresh_dir("mappo_lr");
  runner::TrainerOptions quiet;
  quiet.quiet = true;
  REQUIRE(runner::train(x, dir, quiet).finished);
  auto rows = read_metrics_jsonl((fs::path(dir) / "metrics.jsonl").string());
  REQUIRE(test::check_linear_lr_rows(rows, "losses/actor_lr", 1e-3, 800) >= 5);
}

TEST_CASE("dead agents (only the no-op available) are masked out", "[algos][mappo]") {
  auto avail = torch::tensor({{1, 0, 0}, {0, 1, 1}, {1, 1, 1}, {1, 0, 1}}).to(torch::kBool);
  auto m = algos::active_agent_mask(avail);
  REQUIRE(m[0].item<float>() == 0.0f);
  REQUIRE(m[1].item<float>() == 1.0f);
  REQUIRE(m[2].item<float>() == 1.0f);  // mmdp: everything available, alive
  REQUIRE(m[3].item<float>() == 1.0f);
}

TEST_CASE("MAPPO: a run stopped at N and resumed to 2N equals the uninterrupted run",
          "[runner][resume][mappo]") {
  for (int variant : {0, 1, 2}) {
    INFO("variant " << variant
                    << " (0: GRU, 1: MLP, 2: GRU on chunks, PopArt, AS, linear lr and entropy)");
    auto config = test::small_qmix_config(1200, 2);
    config["env"] = {{"name", "tiger_trap"}};
    config["algo"] = {{"name", "mappo"},
                      {"ppo_epochs", 3},
                      {"num_mini_batch", 2},
                      {"hidden", 16},
                      {"recurrent", variant != 1}};
    if (variant == 2) {
      config["algo"]["data_chunk_length"] = 2;
      config["algo"]["popart"] = true;
      config["algo"]["critic_input"] = "agent_specific";
      config["algo"]["lr_schedule"] = "linear";
      config["algo"]["lr_decay_env_steps"] = 1200;
      config["algo"]["entropy_schedule"] = "linear";
      config["algo"]["entropy_decay_env_steps"] = 900;
    }
    auto x = runner::parse_experiment(config, "mappo_resume");
    auto c = test::compare_resume(x, "mappo_resume", 600);
    REQUIRE(c.full_finished);
    REQUIRE(c.stopped_early);
    REQUIRE(c.resumed_finished);
    REQUIRE(c.full_rows.size() >= 8);
    REQUIRE(test::same_rows(c.full_rows, c.resumed_rows));
    REQUIRE(c.full_parameters == c.resumed_parameters);
  }
}
