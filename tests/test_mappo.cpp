// MAPPO's pieces on hand-computed values: GAE, the PPO losses, ValueNorm, dead-agent
// masks; and exact resume of a MAPPO run.
#include <cmath>
#include <filesystem>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "modules/value_normalizer.h"
#include "resume_check.h"
#include "utopia/algos/mappo/gae.h"
#include "utopia/algos/mappo/mappo.h"
#include "utopia/algos/mappo/ppo_loss.h"
#include "utopia/core/checkpoint_file.h"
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
  for (bool recurrent : {true, false}) {
    INFO("recurrent " << recurrent);
    auto config = test::small_qmix_config(1200, 2);
    config["env"] = {{"name", "tiger_trap"}};
    config["algo"] = {{"name", "mappo"},
                      {"ppo_epochs", 3},
                      {"num_mini_batch", 2},
                      {"hidden", 16},
                      {"recurrent", recurrent}};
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
