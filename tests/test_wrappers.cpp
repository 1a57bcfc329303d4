// The noise wrappers do what environments.md says, and nothing else.
#include <cmath>

#include <catch2/catch.hpp>

#include "env_test_util.h"
#include "envs/smacsim/smacsim.h"
#include "envs/wrappers/wrapper.h"

using namespace utopia;

TEST_CASE("distractors: AR(1) features, untouched by actions, appended to obs and state",
          "[envs][wrappers]") {
  auto env =
      test::make(R"({"name": "mmdp", "wrappers": [{"name": "distractors", "k": 2, "rho": 0.9}]})");
  const auto& s = env->spec();
  REQUIRE(s.obs_dim == 11 + 2);
  REQUIRE(s.state_dim == 11 + 2 * 2);
  REQUIRE(s.noise_obs_features == std::vector<int>{11, 12});
  auto* wrapper = dynamic_cast<envs::Distractors*>(env.get());
  REQUIRE(wrapper);

  // One long run: the lag-1 correlation is rho and the variance stays 1.
  double sum = 0, sum_sq = 0, sum_lag = 0;
  int n = 0;
  env->reset(1);
  std::vector<float> obs(static_cast<size_t>(2 * s.obs_dim));
  std::vector<float> state(static_cast<size_t>(s.state_dim));
  int64_t stay[2] = {0, 0};
  for (int episode = 0; episode < 200; ++episode) {
    env->reset(static_cast<uint64_t>(episode));
    float prev = wrapper->features()[0];
    for (int t = 0; t < 20; ++t) {
      env->step(stay);
      float cur = wrapper->features()[0];
      sum += cur, sum_sq += cur * cur, sum_lag += cur * prev, ++n;
      prev = cur;
    }
    env->write_obs(obs.data());
    env->write_state(state.data());
    REQUIRE(obs[11] == wrapper->features()[0]);
    REQUIRE(obs[static_cast<size_t>(s.obs_dim) + 12] == wrapper->features()[3]);
    REQUIRE(state[11 + 3] == wrapper->features()[3]);
  }
  double mean = sum / n, var = sum_sq / n - mean * mean;
  REQUIRE(std::abs(mean) < 0.15);
  REQUIRE(var == Approx(1.0).margin(0.15));
  REQUIRE(sum_lag / n == Approx(0.9).margin(0.05));

  // Actions do not touch them: same seed, other actions, same features.
  auto other = test::make(R"({"name": "mmdp", "wrappers": [{"name": "distractors", "k": 2}]})");
  env->reset(42);
  other->reset(42);
  int64_t forward[2] = {1, 1};
  for (int t = 0; t < 10; ++t) {
    env->step(stay);
    other->step(forward);
  }
  REQUIRE(wrapper->features() == dynamic_cast<envs::Distractors*>(other.get())->features());
}

TEST_CASE("controlled_distractors: the agent's own action moves its features by a fixed map",
          "[envs][wrappers]") {
  auto env = test::make(
      R"({"name": "mmdp", "wrappers": [{"name": "controlled_distractors", "k": 3, "max_step": 0.1}]})");
  auto* w = dynamic_cast<envs::ControlledDistractors*>(env.get());
  REQUIRE(w);
  env->reset(3);
  std::vector<float> before = w->features();
  int64_t actions[2] = {1, 2};
  auto r = env->step(actions);
  REQUIRE(r.reward == -1.0f);  // the reward is the inner env's
  for (int agent = 0; agent < 2; ++agent)
    for (int j = 0; j < 3; ++j) {
      float expected = std::clamp(before[static_cast<size_t>(agent * 3 + j)] +
                                      w->step_map()[static_cast<size_t>(actions[agent] * 3 + j)],
                                  -1.0f, 1.0f);
      REQUIRE(w->features()[static_cast<size_t>(agent * 3 + j)] == Approx(expected));
    }
  for (float m : w->step_map()) REQUIRE(std::abs(m) <= 0.1f);
  // The map is fixed: another copy has the same one.
  auto copy = test::make(
      R"({"name": "mmdp", "wrappers": [{"name": "controlled_distractors", "k": 3, "max_step": 0.1}]})");
  REQUIRE(dynamic_cast<envs::ControlledDistractors*>(copy.get())->step_map() == w->step_map());
}

TEST_CASE("obs_noise: Gaussian noise of scale sigma on the observation, clean state",
          "[envs][wrappers]") {
  auto clean = test::make(R"({"name": "tiger_trap"})");
  auto noisy =
      test::make(R"({"name": "tiger_trap", "wrappers": [{"name": "obs_noise", "sigma": 0.5}]})");
  REQUIRE(noisy->spec().obs_dim == clean->spec().obs_dim);
  std::vector<float> a(20), b(20), b2(20), sa(10), sb(10);
  double sum_sq = 0;
  int n = 0;
  for (uint64_t seed = 0; seed < 200; ++seed) {
    clean->reset(seed);
    noisy->reset(seed);
    clean->write_obs(a.data());
    noisy->write_obs(b.data());
    noisy->write_obs(b2.data());
    REQUIRE(b == b2);  // reading twice gives the same numbers
    clean->write_state(sa.data());
    noisy->write_state(sb.data());
    REQUIRE(sa == sb);
    for (size_t i = 0; i < a.size(); ++i) sum_sq += (b[i] - a[i]) * (b[i] - a[i]), ++n;
  }
  REQUIRE(std::sqrt(sum_sq / n) == Approx(0.5).margin(0.03));
}

TEST_CASE("feature groups: the task's features, then one group per wrapper's feature name",
          "[envs][wrappers]") {
  auto env = test::make(R"({"name": "mmdp", "wrappers": [{"name": "distractors", "k": 2},
                            {"name": "controlled_distractors", "k": 1}]})");
  const auto groups = envs::obs_feature_groups(env->spec());
  REQUIRE(groups.size() == 3);
  REQUIRE(groups[0].name == "task");
  REQUIRE(groups[0].features == std::vector<int64_t>{0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10});
  REQUIRE(groups[1].name == "distractor");
  REQUIRE(groups[1].features == std::vector<int64_t>{11, 12});
  REQUIRE(groups[2].name == "controlled_distractor");
  REQUIRE(groups[2].features == std::vector<int64_t>{13});
  // Without wrappers every feature is the task's.
  REQUIRE(envs::obs_feature_groups(test::make(R"({"name": "mmdp"})")->spec()).size() == 1);
}

TEST_CASE("obs_feature_entities: one index per entity, by the features' names",
          "[envs][wrappers]") {
  // smacsim 3m: 4 move features, 3 enemies and 2 allies of 5 features each, own health,
  // then 2 AR(1) and 1 controlled distractor, each an entity of its own.
  auto env = test::make(R"({"name": "smacsim", "map": "3m", "wrappers": [
                            {"name": "distractors", "k": 2},
                            {"name": "controlled_distractors", "k": 1}]})");
  std::vector<int64_t> expected = {0, 0, 0, 0};
  for (int64_t unit = 1; unit <= 5; ++unit)
    for (int k = 0; k < 5; ++k) expected.push_back(unit);
  for (int64_t e : {6, 7, 8, 9}) expected.push_back(e);
  REQUIRE(envs::obs_feature_entities(env->spec()) == expected);
  // mmdp's names (own_at_S1 is own's, not an entity of its own); a feature a wrapper added
  // and one without a name are entities of their own, whatever their names.
  envs::EnvSpec spec;
  spec.obs_dim = 8;
  spec.obs_features = {"own_at_I",   "own_at_S1", "mate_at_S1", "time",
                       "enemy12_dx", "own_noise", "own_noise"};
  spec.noise_obs_features = {5, 6};
  REQUIRE(envs::obs_feature_entities(spec) == std::vector<int64_t>{0, 0, 1, 2, 3, 4, 5, 6});
}

TEST_CASE("innermost: the env under every wrapper, stepped by the wrapped one",
          "[envs][wrappers]") {
  auto env = test::make(R"({"name": "smacsim", "map": "3m", "wrappers": [
                            {"name": "distractors", "k": 2},
                            {"name": "controlled_distractors", "k": 1}]})");
  const auto* world = dynamic_cast<const envs::smacsim::Smacsim*>(&env->innermost());
  REQUIRE(world);
  REQUIRE(dynamic_cast<const envs::Wrapper*>(env.get()));
  REQUIRE(&world->innermost() == world);
  // Stepping the outer env moves the inner world: its step counter follows.
  env->reset(3);
  REQUIRE(world->episode_step() == 0);
  std::vector<uint8_t> avail(static_cast<size_t>(3 * env->spec().n_actions));
  env->write_avail_actions(avail.data());
  const int64_t stop = 1;  // smacsim's "stop", available to every living unit
  REQUIRE(avail[static_cast<size_t>(stop)] == 1);
  const int64_t actions[3] = {stop, stop, stop};
  env->step(actions);
  REQUIRE(world->episode_step() == 1);
  REQUIRE(world->units().size() == 6);
}
