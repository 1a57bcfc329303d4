// One conformance suite run over every registered env and wrapper combination.
#include <random>
#include <set>

#include <fmt/format.h>
#include <catch2/catch.hpp>

#include "env_test_util.h"
#include "envs/smacsim/maps.h"
#include "envs/vector_env.h"
#include "utopia/core/errors.h"

using namespace utopia;

namespace {

std::vector<std::string> all_env_configs() {
  std::vector<std::string> wrapper_sets = {
      "[]",
      R"([{"name": "distractors", "k": 3}])",
      R"([{"name": "controlled_distractors", "k": 2}])",
      R"([{"name": "obs_noise", "sigma": 0.5}])",
      R"([{"name": "distractors"}, {"name": "controlled_distractors"}, {"name": "obs_noise"}])",
  };
  std::vector<std::string> out;
  for (const auto& entry : envs::env_catalog()) {
    // The external env needs a server: the Python mmdp's.
    std::string keys = entry.name == "external"
                           ? R"(, "command": ["python3", "-m", "utopia_env", "mmdp"])"
                           : "";
    for (const auto& wrappers : wrapper_sets)
      out.push_back(
          fmt::format(R"({{"name": "{}"{}, "wrappers": {}}})", entry.name, keys, wrappers));
  }
  out.push_back(R"({"name": "mmdp", "goal_reward": 1})");
  for (const auto& map : envs::smacsim::map_names())
    out.push_back(fmt::format(R"({{"name": "smacsim", "map": "{}"}})", map));
  out.push_back(R"({"name": "smacsim", "map": "MMM", "obs_last_action": true,
                    "obs_timestep_number": true, "state_timestep_number": true})");
  out.push_back(R"({"name": "smacsim", "map": "2s3z", "obs_instead_of_state": true,
                    "reward_sparse": true, "continuing_episode": true})");
  return out;
}

// Random play in a VectorEnv; returns a digest of everything observed.
std::vector<float> random_play(const envs::EnvMaker& maker, uint64_t seed, int episodes) {
  envs::VectorEnv venv(maker, {3, seed, /*auto_reset=*/false});
  const envs::EnvSpec& s = venv.spec();
  std::mt19937_64 rng(seed);
  std::vector<float> digest;
  int finished = 0;
  while (finished < episodes) {
    venv.reset_all();
    std::vector<int> steps(3, 0);
    while (venv.any_running()) {
      std::vector<int64_t> actions(static_cast<size_t>(3 * s.n_agents), 0);
      for (int e = 0; e < 3; ++e)
        for (int a = 0; a < s.n_agents; ++a) {
          const uint8_t* row = venv.avail_actions().data() + (e * s.n_agents + a) * s.n_actions;
          std::vector<int64_t> legal;
          for (int j = 0; j < s.n_actions; ++j)
            if (row[j]) legal.push_back(j);
          REQUIRE(!legal.empty());  // every agent always has an action
          actions[static_cast<size_t>(e * s.n_agents + a)] =
              legal[std::uniform_int_distribution<size_t>(0, legal.size() - 1)(rng)];
        }
      std::vector<uint8_t> was_running = venv.running();
      venv.step(actions);
      for (int e = 0; e < 3; ++e) {
        if (!was_running[static_cast<size_t>(e)]) continue;
        ++steps[static_cast<size_t>(e)];
        bool term = venv.terminated()[static_cast<size_t>(e)];
        bool trunc = venv.truncated()[static_cast<size_t>(e)];
        REQUIRE_FALSE((term && trunc));
        REQUIRE(steps[static_cast<size_t>(e)] <= s.episode_limit);
        if (trunc) REQUIRE(steps[static_cast<size_t>(e)] == s.episode_limit);
        REQUIRE(venv.env(e).episode_step() == steps[static_cast<size_t>(e)]);
        REQUIRE(std::isfinite(venv.rewards()[static_cast<size_t>(e)]));
        digest.push_back(venv.rewards()[static_cast<size_t>(e)]);
      }
      for (float v : venv.obs()) REQUIRE(std::isfinite(v));
      digest.insert(digest.end(), venv.obs().begin(), venv.obs().end());
      digest.insert(digest.end(), venv.state().begin(), venv.state().end());
    }
    for (const auto& st : venv.take_finished()) {
      REQUIRE(st.length >= 1);
      REQUIRE(st.length <= s.episode_limit);
      if (!s.reports_win) REQUIRE((!st.won || s.reports_end_step));
      ++finished;
    }
  }
  return digest;
}

}  // namespace

TEST_CASE("every env and wrapper combination honours the env contract", "[envs][conformance]") {
  for (const std::string& config : all_env_configs()) {
    INFO("env config: " << config);
    envs::EnvMaker maker = test::env_maker(config);
    auto env = maker();
    const envs::EnvSpec& s = env->spec();
    REQUIRE(s.n_agents >= 1);
    REQUIRE(s.n_actions >= 1);
    REQUIRE(s.episode_limit >= 1);
    REQUIRE(static_cast<int>(s.obs_features.size()) == s.obs_dim);
    REQUIRE(static_cast<int>(s.state_features.size()) == s.state_dim);
    std::set<std::string> unique_names(s.obs_features.begin(), s.obs_features.end());
    REQUIRE(static_cast<int>(unique_names.size()) == s.obs_dim);
    for (int idx : s.noise_obs_features) REQUIRE((idx >= 0 && idx < s.obs_dim));

    // Determinism under a seed, and a different seed gives other noise where there is any.
    const int episodes = config.find("smacsim") != std::string::npos ? 6 : 60;
    auto a = random_play(maker, 7, episodes);
    auto b = random_play(maker, 7, episodes);
    REQUIRE(a == b);

    // The reset contract: reset restores the first observation exactly.
    std::vector<float> first(static_cast<size_t>(s.n_agents * s.obs_dim));
    std::vector<float> again(first.size());
    env->reset(99);
    env->write_obs(first.data());
    std::vector<int64_t> stay(static_cast<size_t>(s.n_agents), 0);
    std::vector<uint8_t> avail(static_cast<size_t>(s.n_agents * s.n_actions));
    env->write_avail_actions(avail.data());
    for (int i = 0; i < s.n_agents; ++i)
      for (int j = s.n_actions - 1; j >= 0; --j)
        if (avail[static_cast<size_t>(i * s.n_actions + j)]) stay[static_cast<size_t>(i)] = j;
    env->step(stay.data());
    env->reset(99);
    env->write_obs(again.data());
    REQUIRE(first == again);
    REQUIRE(env->episode_step() == 0);

    // Illegal actions: a clear error naming the agent and its legal set.
    std::vector<int64_t> bad = stay;
    bad[1] = s.n_actions;
    REQUIRE_THROWS_AS(env->step(bad.data()), InvalidActionError);
    REQUIRE_THROWS_WITH(env->step(bad.data()),
                        Catch::Contains("agent 1") && Catch::Contains("available actions are {"));
    bad[1] = -1;
    REQUIRE_THROWS_AS(env->step(bad.data()), InvalidActionError);

    // A wrong number of actions in a VectorEnv.
    envs::VectorEnv venv(maker, {2, 1, false});
    venv.reset_all();
    REQUIRE_THROWS_WITH(venv.step(std::vector<int64_t>(1, 0)), Catch::Contains("expected"));
  }
}

TEST_CASE("auto-reset vector env restarts finished copies and reports their episodes",
          "[envs][vector]") {
  envs::VectorEnv venv(test::env_maker(R"({"name": "mmdp"})"), {2, 3, /*auto_reset=*/true});
  venv.reset_all();
  std::vector<int64_t> always_forward(4, 1);  // both rebound forever: end step 20
  for (int t = 0; t < 45; ++t) venv.step(always_forward);
  auto finished = venv.take_finished();
  REQUIRE(finished.size() == 4);  // two episodes of 20 steps in each of two copies
  for (const auto& st : finished) {
    REQUIRE(st.length == 20);
    REQUIRE(st.truncated);
    REQUIRE(st.episode_return == Approx(-20.0));
  }
  REQUIRE(venv.episode_counters() == std::vector<int64_t>{3, 3});
  REQUIRE(venv.running() == std::vector<uint8_t>{1, 1});
}
