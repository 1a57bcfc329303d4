// mmdp dynamics on hand-worked cases.
#include <catch2/catch.hpp>

#include "envs/mmdp/mmdp.h"

using utopia::envs::Mmdp;
using utopia::envs::MmdpOptions;

namespace {
constexpr int64_t S = Mmdp::kStay, F = Mmdp::kForward, B = Mmdp::kBack;
}

TEST_CASE("mmdp: one agent waiting a step reaches the optimum at step 5", "[envs][mmdp]") {
  for (double goal : {1.0, 20.0}) {
    Mmdp env(MmdpOptions{goal, 20});
    env.reset(0);
    int64_t plan[5][2] = {{F, S}, {F, F}, {F, F}, {F, F}, {S, F}};
    double ret = 0;
    int expected_nodes[5][2] = {{1, 0}, {2, 1}, {3, 2}, {4, 3}, {4, 4}};
    for (int t = 0; t < 5; ++t) {
      auto r = env.step(plan[t]);
      ret += r.reward;
      REQUIRE(env.node(0) == expected_nodes[t][0]);
      REQUIRE(env.node(1) == expected_nodes[t][1]);
      REQUIRE(r.terminated == (t == 4));
      REQUIRE_FALSE(r.truncated);
    }
    REQUIRE(ret == Approx(-4.0 + goal));  // 16 for (-1, 20), -3 for (-1, 1)
    REQUIRE(env.episode_step() == 5);
  }
}

TEST_CASE("mmdp: agents meeting on B rebound to their start nodes", "[envs][mmdp]") {
  Mmdp env;
  env.reset(0);
  int64_t forward[2] = {F, F};
  env.step(forward);  // both on S1
  REQUIRE(env.node(0) == 1);
  auto r = env.step(forward);  // both on B: rebound
  REQUIRE(env.node(0) == Mmdp::kInit);
  REQUIRE(env.node(1) == Mmdp::kInit);
  REQUIRE(r.reward == -1.0f);
  double ret = -2;
  for (int t = 2; t < 20; ++t) {
    r = env.step(forward);
    ret += r.reward;
    REQUIRE(r.truncated == (t == 19));
    REQUIRE_FALSE(r.terminated);
  }
  REQUIRE(ret == Approx(-20.0));
}

TEST_CASE("mmdp: back from I stays, G is absorbing, observations are one-hot", "[envs][mmdp]") {
  Mmdp env;
  env.reset(0);
  int64_t back[2] = {B, B};
  env.step(back);
  REQUIRE(env.node(0) == Mmdp::kInit);
  int64_t a[2] = {F, S};
  for (int t = 0; t < 4; ++t) env.step(a);  // agent 0 reaches G alone at step 5
  REQUIRE(env.node(0) == Mmdp::kGoal);
  int64_t b[2] = {B, S};
  auto r = env.step(b);
  REQUIRE(env.node(0) == Mmdp::kGoal);  // absorbing
  REQUIRE(r.reward == -1.0f);           // teammate not there yet
  float obs[22];
  env.write_obs(obs);
  // agent 0: own G, mate I, time 6/20
  float expected0[11] = {0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0.3f};
  for (int i = 0; i < 11; ++i) REQUIRE(obs[i] == Approx(expected0[i]));
  REQUIRE(obs[11 + 0] == 1.0f);      // agent 1 own I
  REQUIRE(obs[11 + 5 + 4] == 1.0f);  // its mate at G
  float state[11];
  env.write_state(state);
  REQUIRE(state[4] == 1.0f);
  REQUIRE(state[5] == 1.0f);
  REQUIRE(state[10] == Approx(0.3f));
}
