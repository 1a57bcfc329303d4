// The QMIX family's networks and acting: monotonic mixing, sequence vs step-by-step
// recurrence, epsilon schedule, action masking.
#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "envs/mmdp/mmdp.h"
#include "envs/tiger_trap/tiger_trap.h"
#include "modules/qmix_mixer.h"
#include "modules/recurrent_agent.h"
#include "utopia/algos/value_based/qmix.h"

using namespace utopia;

TEST_CASE("QMIX mixer is monotonic: dQ_tot/dQ_i >= 0 on random inputs", "[modules][qmix]") {
  torch::manual_seed(0);
  for (int trial = 0; trial < 5; ++trial) {
    modules::QmixMixer mixer(modules::QmixMixerOptions{5, 12, 32, 64});
    auto qs = (torch::randn({64, 7, 5}) * 10).set_requires_grad(true);
    auto states = torch::randn({64, 7, 12}) * 3;
    auto q_tot = mixer->forward(qs, states);
    REQUIRE(q_tot.sizes() == torch::IntArrayRef({64, 7, 1}));
    // Each output depends only on its own row, so one backward gives every dQ_tot/dQ_i.
    q_tot.sum().backward();
    REQUIRE(qs.grad().min().item<float>() >= 0.0f);
    REQUIRE(qs.grad().max().item<float>() > 0.0f);
  }
}

TEST_CASE("recurrent agent: one sequence call equals stepping one step at a time",
          "[modules][agent]") {
  torch::manual_seed(1);
  modules::RecurrentAgent agent(modules::RecurrentAgentOptions{6, 4, 16});
  auto inputs = torch::randn({3, 5, 6});
  auto [q_seq, h_seq] = agent->forward(inputs, agent->initial_state(3));
  auto h = agent->initial_state(3);
  for (int64_t t = 0; t < 5; ++t) {
    auto [q_t, h_next] = agent->forward(inputs.slice(1, t, t + 1), h);
    REQUIRE(torch::allclose(q_t.squeeze(1), q_seq.select(1, t), 1e-5, 1e-6));
    h = h_next;
  }
  REQUIRE(torch::allclose(h, h_seq, 1e-5, 1e-6));
}

TEST_CASE("epsilon anneals linearly and then stays", "[algos][qmix]") {
  algos::QmixOptions o;
  o.epsilon_start = 1.0;
  o.epsilon_finish = 0.05;
  o.epsilon_anneal_steps = 1000;
  REQUIRE(algos::epsilon_at(o, 0) == Approx(1.0));
  REQUIRE(algos::epsilon_at(o, 500) == Approx(0.525));
  REQUIRE(algos::epsilon_at(o, 1000) == Approx(0.05));
  REQUIRE(algos::epsilon_at(o, 99999) == Approx(0.05));
}

TEST_CASE("QMIX acting never picks an unavailable action, greedy or exploring", "[algos][qmix]") {
  envs::TigerTrap env;
  for (const char* mixer : {"qmix", "vdn", "iql"}) {
    algos::QmixOptions o;
    o.epsilon_anneal_steps = 0;
    o.epsilon_finish = 0.5;
    o.mixer = mixer;
    algos::Qmix learner(env.spec(), o, 3);
    // Tiger 1 dead (only the no-op), tiger 0 alive (stay or forward).
    env.reset(0);
    int64_t kill[2] = {envs::TigerTrap::kStay, envs::TigerTrap::kForward};
    env.step(kill);
    std::vector<float> obs(20);
    std::vector<uint8_t> avail(6);
    env.write_obs(obs.data());
    env.write_avail_actions(avail.data());
    std::vector<int64_t> actions;
    learner.begin_episodes(1);
    for (int i = 0; i < 200; ++i) {
      learner.act(obs.data(), avail.data(), 1, 0, /*explore=*/i % 2 == 0, actions);
      REQUIRE(actions.size() == 2);
      REQUIRE(avail[static_cast<size_t>(actions[0])] == 1);
      REQUIRE(actions[1] == envs::TigerTrap::kNoop);
    }
  }
}
