// smacsim: SMAC's sizes, reward formula, damage rules and episode-end rules on
// hand-computed cases.
#include <cmath>

#include <catch2/catch.hpp>

#include "envs/smacsim/smacsim.h"
#include "utopia/core/errors.h"

using namespace utopia::envs;
using namespace utopia::envs::smacsim;

namespace {

Smacsim make(const std::string& map, int episode_limit = 0) {
  SmacsimOptions o;
  o.map = map;
  o.cooldown_jitter_loops = 0;
  o.episode_limit = episode_limit;
  return Smacsim(o);
}

// Freezes the enemies (passive dummies) and parks every unit far apart, so that only
// what a test sets up happens.
void park_everyone(Smacsim& env) {
  auto& units = env.mutable_units();
  for (size_t k = 0; k < units.size(); ++k) {
    units[k].x = units[k].ally ? 1.0f + 1.5f * static_cast<float>(k % 20) : 30.0f;
    units[k].y = units[k].ally ? 9.0f : 9.0f + 0.8f * static_cast<float>(k % 18);
    if (!units[k].ally) units[k].order = Unit::kStop;
  }
  env.invalidate();
}

std::vector<int64_t> all_stop(const Smacsim& env) {
  std::vector<uint8_t> avail(static_cast<size_t>(env.n_agents() * env.spec().n_actions));
  env.write_avail_actions(avail.data());
  std::vector<int64_t> a(static_cast<size_t>(env.n_agents()));
  for (int i = 0; i < env.n_agents(); ++i)
    a[static_cast<size_t>(i)] = avail[static_cast<size_t>(i * env.spec().n_actions)] ? 0 : 1;
  return a;
}

}  // namespace

TEST_CASE("smacsim: obs, state and action sizes match SMAC on every map", "[envs][smacsim]") {
  struct Row {
    const char* map;
    int obs, state, actions;
    double max_reward;
  };
  const Row table[] = {
      {"3m", 30, 48, 9, 365},
      {"8m", 80, 168, 14, 640},
      {"25m", 250, 950, 31, 1575},
      {"2s3z", 80, 120, 11, 1020},
      {"3s5z", 128, 216, 14, 1510},
      {"1c3s5z", 162, 270, 15, 1870},
      {"MMM", 160, 290, 16, 1015},
      {"MMM2", 176, 322, 18, 1205},
      {"5m_vs_6m", 55, 98, 12, 530},
      {"8m_vs_9m", 85, 179, 15, 695},
      {"10m_vs_11m", 105, 243, 17, 805},
      {"27m_vs_30m", 285, 1170, 36, 1850},
      {"3s_vs_5z", 48, 68, 11, 1000},
      {"2s_vs_1sc", 17, 27, 7, 510},
      {"2c_vs_64zg", 332, 342, 70, 3080},
      {"corridor", 156, 282, 30, 1280},
      {"6h_vs_8z", 78, 140, 14, 1480},
      {"bane_vs_bane", 336, 984, 30, 1260},
      {"so_many_baneling", 202, 397, 38, 1480},
      {"3s5z_vs_3s6z", 136, 230, 15, 1670},
  };
  REQUIRE(map_names().size() == std::size(table));
  for (const Row& row : table) {
    INFO("map " << row.map);
    Smacsim env = make(row.map);
    CHECK(env.spec().obs_dim == row.obs);
    CHECK(env.spec().state_dim == row.state);
    CHECK(env.spec().n_actions == row.actions);
    CHECK(env.max_reward() == Approx(row.max_reward));
    CHECK(env.spec().episode_limit == map_by_name(row.map).episode_limit);
    for (const Unit& u : env.units())
      if (!u.stats->is_air) CHECK(env.pathable(u.x, u.y));
  }
}

TEST_CASE("smacsim: the shaped reward follows SMAC on damage, kills and the win",
          "[envs][smacsim]") {
  Smacsim env = make("3m");
  park_everyone(env);
  auto& u = env.mutable_units();
  const double scale = 20.0 / 365.0;
  // Ally 0 next to enemy 0 (index 3): one marine volley (6) in the 8 loops of a step.
  u[3].x = u[0].x + 2.0f;
  u[3].y = u[0].y;
  env.invalidate();
  std::vector<int64_t> a = {6, 1, 1};
  auto r = env.step(a.data());
  REQUIRE(u[3].health == Approx(39.0f));
  REQUIRE(r.reward == Approx(6 * scale));
  REQUIRE_FALSE(r.terminated);
  // A kill: the enemy's remaining health plus the death value 10.
  u[3].health = 5;
  u[0].cooldown = 0;
  r = env.step(a.data());
  REQUIRE_FALSE(u[3].alive);
  REQUIRE(r.reward == Approx((5 + 10) * scale));
  // The win: the last two enemies die in the same step: 2 x (5 + 10) + 200.
  for (int e : {4, 5}) {
    u[static_cast<size_t>(e)].health = 5;
    u[static_cast<size_t>(e)].x = u[static_cast<size_t>(e - 3)].x + 2.0f;
    u[static_cast<size_t>(e)].y = u[static_cast<size_t>(e - 3)].y;
  }
  u[1].cooldown = u[2].cooldown = 0;
  env.invalidate();
  std::vector<int64_t> finish = {1, 6 + 1, 6 + 2};
  r = env.step(finish.data());
  REQUIRE(r.terminated);
  REQUIRE(r.won);
  REQUIRE(r.reward == Approx((2 * 15 + 200) * scale));
  REQUIRE(env.dead_enemies() == 3);
  REQUIRE_THROWS(env.step(finish.data()));  // stepping a finished episode is a bug
}

TEST_CASE("smacsim: ally losses count only when reward_only_positive is off", "[envs][smacsim]") {
  for (bool only_positive : {true, false}) {
    SmacsimOptions o;
    o.cooldown_jitter_loops = 0;
    o.reward_only_positive = only_positive;
    Smacsim env(o);
    park_everyone(env);
    auto& u = env.mutable_units();
    u[3].x = u[0].x + 2.0f;
    u[3].y = u[0].y;
    u[3].order = Unit::kAttack;  // the enemy fires one volley at ally 0
    u[3].target = 0;
    env.invalidate();
    std::vector<int64_t> a = {1, 1, 1};
    auto r = env.step(a.data());
    REQUIRE(u[0].health == Approx(39.0f));
    REQUIRE(r.reward == Approx(only_positive ? 0.0 : -0.5 * 6 * 20.0 / 365.0));
  }
}

TEST_CASE("smacsim: damage rules: shields first, armor, bonus, multiple attacks",
          "[envs][smacsim]") {
  SECTION("stalker vs stalker: 13 + 5 (armored) into the shield") {
    Smacsim env = make("2s3z");
    park_everyone(env);
    auto& u = env.mutable_units();
    int enemy_stalker = -1;
    for (int k = env.n_agents(); k < static_cast<int>(u.size()); ++k)
      if (u[static_cast<size_t>(k)].type == UnitType::kStalker) enemy_stalker = k;
    REQUIRE(u[0].type == UnitType::kStalker);
    u[static_cast<size_t>(enemy_stalker)].x = u[0].x + 3.0f;
    u[static_cast<size_t>(enemy_stalker)].y = u[0].y;
    env.invalidate();
    std::vector<int64_t> a(5, 1);
    a[0] = 6 + (enemy_stalker - env.n_agents());
    env.step(a.data());
    REQUIRE(u[static_cast<size_t>(enemy_stalker)].shield == Approx(80.0f - 18.0f));
    REQUIRE(u[static_cast<size_t>(enemy_stalker)].health == Approx(80.0f));
  }
  SECTION("zealot vs zealot: two hits of 8; the part past the shield loses 1 to armor") {
    Smacsim env = make("2s3z");
    park_everyone(env);
    auto& u = env.mutable_units();
    int ally_zealot = 2;  // allies: stalkers (type 0) first, then zealots
    REQUIRE(u[static_cast<size_t>(ally_zealot)].type == UnitType::kZealot);
    int enemy_zealot = env.n_agents();  // enemies keep roster order: stalkers, zealots
    while (u[static_cast<size_t>(enemy_zealot)].type != UnitType::kZealot) ++enemy_zealot;
    Unit& target = u[static_cast<size_t>(enemy_zealot)];
    target.x = u[static_cast<size_t>(ally_zealot)].x + 1.0f;  // touching: melee range
    target.y = u[static_cast<size_t>(ally_zealot)].y;
    target.shield = 3.0f;
    target.loops_since_damage = 0;  // no shield regeneration during the step
    env.invalidate();
    std::vector<int64_t> a(5, 1);
    a[static_cast<size_t>(ally_zealot)] = 6 + (enemy_zealot - env.n_agents());
    env.step(a.data());
    // hit 1: 3 absorbed, 5 - 1 armor = 4; hit 2: 8 - 1 = 7.
    REQUIRE(target.shield == Approx(0.0f));
    REQUIRE(target.health == Approx(100.0f - 4.0f - 7.0f));
  }
  SECTION("marauder vs marauder: 10 + 10 (armored) - 1 armor") {
    Smacsim env = make("MMM");
    park_everyone(env);
    auto& u = env.mutable_units();
    REQUIRE(u[0].type == UnitType::kMarauder);
    int enemy_marauder = env.n_agents();
    while (u[static_cast<size_t>(enemy_marauder)].type != UnitType::kMarauder) ++enemy_marauder;
    u[static_cast<size_t>(enemy_marauder)].x = u[0].x + 3.0f;
    u[static_cast<size_t>(enemy_marauder)].y = u[0].y;
    env.invalidate();
    std::vector<int64_t> a = all_stop(env);
    for (auto& x : a) x = 1;
    a[0] = 6 + (enemy_marauder - env.n_agents());
    env.step(a.data());
    REQUIRE(u[static_cast<size_t>(enemy_marauder)].health == Approx(125.0f - 19.0f));
  }
  SECTION("colossus: the beam hits a unit beside the target too (10 + 5 vs light, x2)") {
    Smacsim env = make("1c3s5z");
    park_everyone(env);
    auto& u = env.mutable_units();
    REQUIRE(u[0].type == UnitType::kColossus);
    std::vector<int> zealots;
    for (int k = env.n_agents(); k < static_cast<int>(u.size()); ++k)
      if (u[static_cast<size_t>(k)].type == UnitType::kZealot) zealots.push_back(k);
    Unit& target = u[static_cast<size_t>(zealots[0])];
    Unit& beside = u[static_cast<size_t>(zealots[1])];
    target.x = u[0].x + 4.0f, target.y = 16.0f;
    beside.x = target.x, beside.y = 17.1f;  // across the shot, within the beam's 1.4
    u[0].y = 16.0f;
    env.invalidate();
    std::vector<int64_t> a(9, 1);
    a[0] = 6 + (zealots[0] - env.n_agents());
    env.step(a.data());
    REQUIRE(target.shield == Approx(50.0f - 30.0f));
    REQUIRE(beside.shield == Approx(50.0f - 30.0f));
    REQUIRE(u[static_cast<size_t>(zealots[2])].shield == Approx(50.0f));
  }
  SECTION("baneling: explodes on contact, 16 + 19 vs light to all enemies around") {
    Smacsim env = make("bane_vs_bane");
    park_everyone(env);
    auto& u = env.mutable_units();
    REQUIRE(u[0].type == UnitType::kBaneling);
    std::vector<int> lings;
    for (int k = env.n_agents(); k < static_cast<int>(u.size()); ++k)
      if (u[static_cast<size_t>(k)].type == UnitType::kZergling) lings.push_back(k);
    u[static_cast<size_t>(lings[0])].x = u[0].x + 0.8f, u[static_cast<size_t>(lings[0])].y = u[0].y;
    u[static_cast<size_t>(lings[1])].x = u[0].x - 1.5f, u[static_cast<size_t>(lings[1])].y = u[0].y;
    env.invalidate();
    std::vector<int64_t> a = all_stop(env);
    for (auto& x : a) x = x == 0 ? 0 : 1;
    a[0] = 6 + (lings[0] - env.n_agents());
    env.step(a.data());
    REQUIRE_FALSE(u[0].alive);                              // the baneling is spent
    REQUIRE_FALSE(u[static_cast<size_t>(lings[0])].alive);  // 35 damage kills a zergling
    REQUIRE_FALSE(u[static_cast<size_t>(lings[1])].alive);  // in the area as well
    REQUIRE(u[static_cast<size_t>(lings[2])].alive);
  }
}

TEST_CASE("smacsim: a medivac heals 9 hp per second for 1 energy per 3 hp", "[envs][smacsim]") {
  Smacsim env = make("MMM");
  park_everyone(env);
  auto& u = env.mutable_units();
  int medivac = env.n_agents() - 1;  // allies ordered marauder, marine, medivac
  REQUIRE(u[static_cast<size_t>(medivac)].type == UnitType::kMedivac);
  u[2].health = 20.0f;  // a marine
  u[static_cast<size_t>(medivac)].x = u[2].x + 1.5f;
  u[static_cast<size_t>(medivac)].y = u[2].y;
  env.invalidate();
  std::vector<int64_t> a(10, 1);
  a[static_cast<size_t>(medivac)] = 6 + 2;  // heal ally 2
  env.step(a.data());
  REQUIRE(u[2].health == Approx(20.0f + 9.0f * 0.5f));
  REQUIRE(u[static_cast<size_t>(medivac)].energy == Approx(50.0f - 4.5f / 3.0f + 0.5625f * 0.5f));
  // It cannot target itself or the enemy: its target actions are allies.
  std::vector<uint8_t> avail(static_cast<size_t>(10 * env.spec().n_actions));
  env.write_avail_actions(avail.data());
  REQUIRE(avail[static_cast<size_t>(medivac * env.spec().n_actions + 6 + medivac)] == 0);
  REQUIRE(avail[static_cast<size_t>(medivac * env.spec().n_actions + 6 + 2)] == 1);
}

TEST_CASE("smacsim: shields regenerate 2 per second after 10 seconds without damage",
          "[envs][smacsim]") {
  Smacsim env = make("2s3z", 1000);
  park_everyone(env);
  auto& u = env.mutable_units();
  u[0].shield = 10.0f;
  u[0].loops_since_damage = 0;
  std::vector<int64_t> a(5, 1);
  for (int t = 0; t < 19; ++t) env.step(a.data());  // 152 loops: not yet
  REQUIRE(u[0].shield == Approx(10.0f));
  env.step(a.data());  // the 160th loop without damage regenerates 2/16
  REQUIRE(u[0].shield == Approx(10.0f + 2.0f / 16));
  env.step(a.data());  // 8 more loops
  REQUIRE(u[0].shield == Approx(10.0f + 9 * 2.0f / 16));
}

TEST_CASE("smacsim: defeat, draw, MMM medivac rules and timeouts", "[envs][smacsim]") {
  SECTION("defeat: no ally left") {
    Smacsim env = make("3m");
    park_everyone(env);
    for (int i = 0; i < 3; ++i) env.mutable_units()[static_cast<size_t>(i)].health = 0;
    auto a = all_stop(env);
    auto r = env.step(a.data());
    REQUIRE(r.terminated);
    REQUIRE_FALSE(r.won);
  }
  SECTION("draw: both sides empty, no bonus") {
    Smacsim env = make("3m");
    park_everyone(env);
    for (auto& u : env.mutable_units()) u.health = 0;
    auto a = all_stop(env);
    auto r = env.step(a.data());
    REQUIRE(r.terminated);
    REQUIRE_FALSE(r.won);
    REQUIRE(r.reward == Approx(3 * 10 * 20.0 / 365.0));  // the kills still count, not the win
  }
  SECTION("MMM: only ally medivacs left is a defeat; only an enemy medivac left is a win") {
    Smacsim lost = make("MMM");
    park_everyone(lost);
    for (int i = 0; i < 9; ++i) lost.mutable_units()[static_cast<size_t>(i)].health = 0;
    auto a = all_stop(lost);
    auto r = lost.step(a.data());
    REQUIRE(r.terminated);
    REQUIRE_FALSE(r.won);

    Smacsim won = make("MMM");
    park_everyone(won);
    for (size_t k = 10; k < won.units().size(); ++k)
      if (won.units()[k].type != UnitType::kMedivac) won.mutable_units()[k].health = 0;
    auto b = all_stop(won);
    r = won.step(b.data());
    REQUIRE(r.terminated);
    REQUIRE(r.won);
  }
  SECTION("timeout: terminal by default (SMAC), truncated with continuing_episode") {
    for (bool continuing : {false, true}) {
      SmacsimOptions o;
      o.episode_limit = 3;
      o.continuing_episode = continuing;
      Smacsim env(o);
      park_everyone(env);
      auto a = all_stop(env);
      StepResult r;
      for (int t = 0; t < 3; ++t) r = env.step(a.data());
      REQUIRE(r.terminated == !continuing);
      REQUIRE(r.truncated == continuing);
      REQUIRE_FALSE(r.won);
      REQUIRE(r.reward == 0.0f);
    }
  }
}

TEST_CASE("smacsim: observation layout and availability on a worked 3m case", "[envs][smacsim]") {
  Smacsim env = make("3m");
  park_everyone(env);
  auto& u = env.mutable_units();
  u[0].x = 10, u[0].y = 16;
  u[1].x = 13, u[1].y = 16;  // 3 east of agent 0
  u[3].x = 14, u[3].y = 20;  // enemy 0: dx 4, dy 4 from agent 0 (dist 5.66)
  u[3].health = 22.5f;
  u[4].x = 19.5f, u[4].y = 16;  // enemy 1: 9.5 away: unseen
  u[2].health = 0;              // agent 2 dead
  u[2].alive = false;
  env.invalidate();
  std::vector<float> obs(3 * 30);
  std::vector<uint8_t> avail(3 * 9);
  env.write_obs(obs.data());
  env.write_avail_actions(avail.data());
  REQUIRE(avail[0] == 0);  // alive: no no-op
  REQUIRE(avail[1] == 1);
  REQUIRE(avail[6] == 1);  // enemy 0 within 6
  REQUIRE(avail[7] == 0);  // enemy 1 out of range
  const float* o = obs.data();
  for (int d = 0; d < 4; ++d) REQUIRE(o[d] == 1.0f);  // open strip around (10, 16)
  const float dist = std::sqrt(32.0f);
  REQUIRE(o[4] == 1.0f);  // enemy 0 attackable
  REQUIRE(o[5] == Approx(dist / 9));
  REQUIRE(o[6] == Approx(4.0f / 9));
  REQUIRE(o[7] == Approx(4.0f / 9));
  REQUIRE(o[8] == Approx(0.5f));                       // health
  for (int k = 9; k < 14; ++k) REQUIRE(o[k] == 0.0f);  // enemy 1 unseen
  REQUIRE(o[19] == 1.0f);                              // ally row 0 = agent 1: visible
  REQUIRE(o[20] == Approx(3.0f / 9));
  REQUIRE(o[21] == Approx(3.0f / 9));
  REQUIRE(o[23] == Approx(1.0f));
  for (int k = 24; k < 29; ++k) REQUIRE(o[k] == 0.0f);  // agent 2 dead
  REQUIRE(o[29] == Approx(1.0f));                       // own health
  for (int k = 60; k < 90; ++k)
    REQUIRE(obs[static_cast<size_t>(k)] == 0.0f);  // dead agent sees nothing
  REQUIRE(avail[18] == 1);                         // dead agent: no-op only
  for (int k = 19; k < 27; ++k) REQUIRE(avail[static_cast<size_t>(k)] == 0);
  std::vector<float> state(48);
  env.write_state(state.data());
  REQUIRE(state[0] == Approx(1.0f));
  REQUIRE(state[2] == Approx((10.0f - 16.0f) / 32.0f));
  REQUIRE(state[12] == Approx(0.5f));  // enemy 0 health
  REQUIRE(state[13] == Approx((14.0f - 16.0f) / 32.0f));
  REQUIRE(state[14] == Approx((20.0f - 16.0f) / 32.0f));
  for (int k = 21; k < 48; ++k)
    REQUIRE(state[static_cast<size_t>(k)] == 0.0f);  // no last actions yet
  std::vector<int64_t> a = {6, 1, 0};
  env.step(a.data());
  env.write_state(state.data());
  REQUIRE(state[21 + 6] == 1.0f);       // agent 0's last action: attack enemy 0
  REQUIRE(state[21 + 9 + 1] == 1.0f);   // agent 1: stop
  REQUIRE(state[21 + 18 + 0] == 1.0f);  // agent 2: no-op
  std::vector<int64_t> bad = {0, 1, 0};
  REQUIRE_THROWS_WITH(env.step(bad.data()), Catch::Contains("agent 0"));
}

TEST_CASE(
    "smacsim heuristic_ai: SMAC's scripted agents attack the nearest enemy, walking into range",
    "[envs][smacsim]") {
  SmacsimOptions o;
  o.cooldown_jitter_loops = 0;
  o.heuristic_ai = true;
  Smacsim env(o);
  park_everyone(env);
  auto& u = env.mutable_units();
  u[0].x = 10, u[0].y = 16;
  u[4].x = 20, u[4].y = 16;  // enemy 1: nearest to agent 0, 10 away (out of attack range)
  u[3].x = 21, u[3].y = 17;
  env.invalidate();
  std::vector<int64_t> ignored = all_stop(env);  // the env plays its own policy
  env.step(ignored.data());
  REQUIRE(u[0].order == Unit::kAttack);
  REQUIRE(u[0].target == 4);
  REQUIRE(u[0].x == Approx(10.0f + 2.25f * 0.5f));  // walked a full step toward it
  std::vector<float> state(48);
  env.write_state(state.data());
  REQUIRE(state[21 + 6 + 1] == 1.0f);  // recorded as "attack enemy 1"
  for (int t = 0; t < 4; ++t) env.step(ignored.data());
  REQUIRE(u[4].health < 45.0f);  // in range now, and firing
  REQUIRE(u[0].target == 4);     // the target sticks while it lives
}

TEST_CASE("smacsim: the first shot at a new target waits target_switch_delay_loops",
          "[envs][smacsim]") {
  for (int delay : {0, 4}) {
    SmacsimOptions o;
    o.cooldown_jitter_loops = 0;
    o.target_switch_delay_loops = delay;
    Smacsim env(o);
    park_everyone(env);
    auto& u = env.mutable_units();
    u[3].x = u[0].x;  // 3 above ally 0, in its range, attack-moving; the other allies are farther
    u[3].y = u[0].y + 3.0f;
    u[3].order = Unit::kAttackMove;
    u[3].goal_x = u[3].x;
    u[3].goal_y = u[3].y;
    int first_hit = -1;
    for (int loop = 1; loop <= 10 && first_hit < 0; ++loop) {
      env.run_loop();
      if (u[0].health < 45.0f) first_hit = loop;
    }
    REQUIRE(first_hit == delay + 1);
  }
}
