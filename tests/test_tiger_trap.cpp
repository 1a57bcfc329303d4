// tiger_trap dynamics on hand-worked cases.
#include <catch2/catch.hpp>

#include "envs/tiger_trap/tiger_trap.h"
#include "utopia/core/errors.h"

using utopia::envs::TigerTrap;

namespace {
constexpr int64_t N = TigerTrap::kNoop, S = TigerTrap::kStay, F = TigerTrap::kForward;
}

TEST_CASE("tiger_trap: one tiger's sacrifice lets the other reach the meat: return 9",
          "[envs][tiger]") {
  TigerTrap env;
  env.reset(5);
  int64_t t1[2] = {F, S};
  auto r = env.step(t1);
  REQUIRE(r.reward == -1.0f);
  REQUIRE_FALSE(env.alive(0));
  REQUIRE(env.trap_covered());
  REQUIRE_FALSE(r.terminated);
  uint8_t avail[6];
  env.write_avail_actions(avail);
  REQUIRE(avail[0] == 1);  // dead: no-op only
  REQUIRE(avail[1] == 0);
  REQUIRE(avail[2] == 0);
  int64_t t2[2] = {N, F};
  r = env.step(t2);  // onto the covered trap: safe
  REQUIRE(r.reward == 0.0f);
  REQUIRE(env.alive(1));
  REQUIRE(env.position(1) == TigerTrap::kTrap);
  r = env.step(t2);  // on to the meat
  REQUIRE(r.reward == 10.0f);
  REQUIRE(r.terminated);
  REQUIRE(r.won);
  REQUIRE(env.episode_step() == 3);
}

TEST_CASE("tiger_trap: both stepping in at once both die, and staying gives 0", "[envs][tiger]") {
  TigerTrap env;
  env.reset(1);
  int64_t both[2] = {F, F};
  auto r = env.step(both);
  REQUIRE(r.reward == -2.0f);
  REQUIRE(r.terminated);
  REQUIRE_FALSE(r.won);

  env.reset(2);
  int64_t stay[2] = {S, S};
  double ret = 0;
  for (int t = 0; t < 10; ++t) {
    r = env.step(stay);
    ret += r.reward;
    REQUIRE(r.truncated == (t == 9));
  }
  REQUIRE(ret == 0.0);
}

TEST_CASE("tiger_trap: a dead tiger cannot act, and sees nothing", "[envs][tiger]") {
  TigerTrap env;
  env.reset(3);
  int64_t t1[2] = {S, F};
  env.step(t1);
  int64_t bad[2] = {S, S};
  REQUIRE_THROWS_WITH(env.step(bad), Catch::Contains("agent 1") && Catch::Contains("{0}"));
  float obs[20];
  env.write_obs(obs);
  for (int i = 10; i < 20; ++i) REQUIRE(obs[i] == 0.0f);
  REQUIRE(obs[2] == 1.0f);  // tiger 0 alive
  REQUIRE(obs[4] == 1.0f);  // sees the covered trap
  REQUIRE(obs[7] == 0.0f);  // sees its mate dead
}

TEST_CASE("tiger_trap: the bird moves at random and never changes the outcome", "[envs][tiger]") {
  TigerTrap a, b;
  a.reset(10);
  b.reset(11);
  int64_t plan[3][2] = {{F, S}, {N, F}, {N, F}};
  double ra = 0, rb = 0;
  bool bird_differs = false;
  for (auto& step : plan) {
    ra += a.step(step).reward;
    rb += b.step(step).reward;
    float sa[10], sb[10];
    a.write_state(sa);
    b.write_state(sb);
    for (int i = 0; i < 7; ++i) REQUIRE(sa[i] == sb[i]);
    bird_differs |= sa[7] != sb[7] || sa[8] != sb[8];
  }
  REQUIRE(ra == rb);
  REQUIRE(bird_differs);
}
