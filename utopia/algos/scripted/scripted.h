// Policies that do not learn: `random` (uniform over available actions) and
// `heuristic` (every agent picks the nearest visible enemy and keeps attacking it,
// walking into range first, which with a grouped army focuses fire, or the weakest
// enemy in range; a medivac heals the most damaged ally in range).
// Experiment files run them with train.env_steps = 0: evaluation only.
#pragma once

#include <random>
#include <string>
#include <vector>

#include "envs/env.h"
#include "utopia/algos/algorithm.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

class ScriptedPolicy : public Algorithm {
 public:
  void begin_episodes(int /*num_envs*/) override {}
  void observe(const data::EpisodeBatch& /*batch*/) override {}
  std::vector<MetricRow> train(int64_t, int64_t) override { return {}; }
  std::vector<std::string> metric_names() const override { return {}; }
  void save(torch::serialize::OutputArchive& archive) const override;
  void load(torch::serialize::InputArchive& archive) override;
  std::vector<float> parameter_snapshot() const override { return {}; }
  // Nothing to share: each rank acts with its own randomness.
  void join(distributed::Group& /*group*/) override {}

 protected:
  ScriptedPolicy(const envs::EnvSpec& spec, uint64_t seed);
  int n_agents_, n_actions_, obs_dim_;
  uint64_t seed_;
  std::mt19937_64 rng_;
};

// Exploring, it draws from its own generator (saved in checkpoints); evaluating, from
// one restarted at every batch of episodes, so evaluations are reproducible.
class RandomPolicy final : public ScriptedPolicy {
 public:
  RandomPolicy(const envs::EnvSpec& spec, uint64_t seed) : ScriptedPolicy(spec, seed) {}
  void begin_episodes(int /*num_envs*/) override { eval_rng_.seed(seed_); }
  void act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps, bool explore,
           std::vector<int64_t>& actions) override;

 private:
  std::mt19937_64 eval_rng_;
};

struct HeuristicOptions {
  // "nearest": each agent keeps the enemy nearest to it when chosen; "weakest": among
  // enemies in attack range, the one with the least health (+ shield), the same choice
  // for every agent that sees the same enemies, so fire converges.
  bool weakest = false;
  // With no enemy in sight: "stop" and wait, or "east": walk east, where SMAC's strip
  // maps (marines, stalkers and zealots, MMM, 1c3s5z, 3s_vs_5z) put the enemy, to meet
  // it on its march (observations carry no position).
  bool search_east = false;
};

HeuristicOptions parse_heuristic_options(ConfigReader& config);

// Reads SMAC-layout observations by feature name (enemy{j}_dist, ally{k}_health, ...),
// so it works on any env that names its features as smacsim does.
class HeuristicPolicy final : public ScriptedPolicy {
 public:
  HeuristicPolicy(const envs::EnvSpec& spec, uint64_t seed, HeuristicOptions options = {});
  void act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps, bool explore,
           std::vector<int64_t>& actions) override;

  void begin_episodes(int num_envs) override;

 private:
  int64_t choose(int row, int agent, const float* obs, const uint8_t* avail);
  struct RowIndex {
    int visible = -1, dist = -1, dx = -1, dy = -1, health = -1, shield = -1;
  };
  HeuristicOptions options_;
  std::vector<RowIndex> enemies_, allies_;
  std::vector<bool> is_healer_;
  std::vector<int> targets_;  // per (env, agent): the enemy being attacked, -1 for none
};

}  // namespace utopia::algos
