#include "utopia/algos/scripted/scripted.h"

#include <algorithm>
#include <cmath>

#include <fmt/format.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>

#include "utopia/algos/serialize.h"
#include "utopia/core/config.h"
#include "utopia/core/errors.h"

namespace utopia::algos {

namespace {
constexpr int64_t kStop = 1, kNorth = 2, kSouth = 3, kEast = 4, kWest = 5, kFirstTarget = 6;

int feature_index(const envs::EnvSpec& spec, const std::string& name) {
  auto it = std::find(spec.obs_features.begin(), spec.obs_features.end(), name);
  return it == spec.obs_features.end() ? -1 : static_cast<int>(it - spec.obs_features.begin());
}
}  // namespace

ScriptedPolicy::ScriptedPolicy(const envs::EnvSpec& spec, uint64_t seed)
    : n_agents_(spec.n_agents),
      n_actions_(spec.n_actions),
      obs_dim_(spec.obs_dim),
      seed_(seed),
      rng_(seed) {}

void ScriptedPolicy::save(torch::serialize::OutputArchive& archive) const {
  write_rng(archive, "rng", rng_);
  write_string(archive, "seed", std::to_string(seed_));
}

void ScriptedPolicy::load(torch::serialize::InputArchive& archive) {
  read_rng(archive, "rng", rng_);
  seed_ = std::stoull(read_string(archive, "seed"));
}

void RandomPolicy::act(const float* /*obs*/, const uint8_t* avail, int num_envs, int64_t,
                       bool explore, std::vector<int64_t>& actions) {
  std::mt19937_64& rng = explore ? rng_ : eval_rng_;
  const int rows = num_envs * n_agents_;
  actions.resize(static_cast<size_t>(rows));
  for (int r = 0; r < rows; ++r) {
    const uint8_t* legal = avail + static_cast<size_t>(r) * n_actions_;
    int count = 0;
    for (int a = 0; a < n_actions_; ++a) count += legal[a];
    int pick = std::uniform_int_distribution<int>(0, std::max(0, count - 1))(rng);
    int64_t choice = 0;
    for (int a = 0; a < n_actions_; ++a)
      if (legal[a] && pick-- == 0) {
        choice = a;
        break;
      }
    actions[static_cast<size_t>(r)] = choice;
  }
}

HeuristicOptions parse_heuristic_options(ConfigReader& c) {
  HeuristicOptions o;
  o.weakest = c.choice("target", "nearest", {"nearest", "weakest"}) == "weakest";
  o.search_east = c.choice("search", "stop", {"stop", "east"}) == "east";
  return o;
}

HeuristicPolicy::HeuristicPolicy(const envs::EnvSpec& spec, uint64_t seed, HeuristicOptions options)
    : ScriptedPolicy(spec, seed), options_(options) {
  const int n_enemies = spec.n_actions - static_cast<int>(kFirstTarget);
  for (int j = 0; j < n_enemies; ++j) {
    RowIndex r;
    std::string p = fmt::format("enemy{}_", j);
    r.visible = feature_index(spec, p + "dist");
    r.dist = r.visible;
    r.dx = feature_index(spec, p + "dx");
    r.dy = feature_index(spec, p + "dy");
    r.health = feature_index(spec, p + "health");
    r.shield = feature_index(spec, p + "shield");
    if (r.dist < 0 || r.dx < 0 || r.dy < 0)
      throw ConfigError(fmt::format(
          "the heuristic policy needs SMAC-layout observations (features enemy{}_dist, _dx, _dy); "
          "env \"{}\" does not name them.",
          j, spec.name));
    enemies_.push_back(r);
  }
  for (int k = 0; k + 1 < spec.n_agents; ++k) {
    RowIndex r;
    std::string p = fmt::format("ally{}_", k);
    r.visible = feature_index(spec, p + "visible");
    r.dist = feature_index(spec, p + "dist");
    r.dx = feature_index(spec, p + "dx");
    r.dy = feature_index(spec, p + "dy");
    r.health = feature_index(spec, p + "health");
    allies_.push_back(r);
  }
  for (int i = 0; i < spec.n_agents; ++i)
    is_healer_.push_back(i < static_cast<int>(spec.agent_unit_types.size()) &&
                         spec.agent_unit_types[static_cast<size_t>(i)] == "medivac");
}

int64_t HeuristicPolicy::choose(int row, int agent, const float* obs, const uint8_t* avail) {
  if (avail[kStop] == 0) return 0;  // dead: only the no-op
  auto move_toward = [&](float dx, float dy) -> int64_t {
    int64_t primary =
        std::abs(dx) >= std::abs(dy) ? (dx > 0 ? kEast : kWest) : (dy > 0 ? kNorth : kSouth);
    int64_t secondary =
        std::abs(dx) >= std::abs(dy) ? (dy > 0 ? kNorth : kSouth) : (dx > 0 ? kEast : kWest);
    if (avail[primary]) return primary;
    if (avail[secondary]) return secondary;
    return kStop;
  };
  if (is_healer_[static_cast<size_t>(agent)]) {
    // Heal the most damaged ally in range; else follow the nearest ally.
    int64_t best = -1;
    float best_health = 1.0f;
    for (int j = 0; j < n_agents_; ++j) {
      if (j == agent || !avail[kFirstTarget + j]) continue;
      int row = j < agent ? j : j - 1;
      const RowIndex& r = allies_[static_cast<size_t>(row)];
      float health = r.health >= 0 ? obs[r.health] : 0.5f;
      if (health < best_health) best_health = health, best = kFirstTarget + j;
    }
    if (best >= 0) return best;
    float nearest = 2.0f, ndx = 0, ndy = 0;
    for (const RowIndex& r : allies_)
      if (r.visible >= 0 && obs[r.visible] > 0 && obs[r.dist] < nearest)
        nearest = obs[r.dist], ndx = obs[r.dx], ndy = obs[r.dy];
    return nearest < 2.0f && nearest > 0.25f ? move_toward(ndx, ndy) : kStop;
  }
  // Keep attacking the enemy chosen when it was the nearest visible one (SMAC's
  // heuristic_ai keeps its target too); walk toward it while it is out of range.
  int& target = targets_[static_cast<size_t>(row)];
  if (target >= 0 && obs[enemies_[static_cast<size_t>(target)].dist] <= 0)
    target = -1;  // dead or unseen
  int nearest_enemy = -1;
  float nearest = 2.0f;
  for (size_t j = 0; j < enemies_.size(); ++j) {
    float dist = obs[enemies_[j].dist];
    if (dist > 0 && dist < nearest) nearest = dist, nearest_enemy = static_cast<int>(j);
  }
  if (options_.weakest) {
    float least = 1e9f;
    int weakest = -1;
    for (size_t j = 0; j < enemies_.size(); ++j) {
      if (!avail[kFirstTarget + static_cast<int64_t>(j)]) continue;
      const RowIndex& r = enemies_[j];
      float left = (r.health >= 0 ? obs[r.health] : 1.0f) + (r.shield >= 0 ? obs[r.shield] : 0.0f);
      if (left < least - 1e-6f) least = left, weakest = static_cast<int>(j);
    }
    if (weakest >= 0) target = weakest;
  }
  if (target < 0) target = nearest_enemy;
  if (target < 0) return options_.search_east && avail[kEast] ? kEast : kStop;
  if (avail[kFirstTarget + target]) return kFirstTarget + target;
  const RowIndex& r = enemies_[static_cast<size_t>(target)];
  return move_toward(obs[r.dx], obs[r.dy]);
}

void HeuristicPolicy::begin_episodes(int num_envs) {
  targets_.assign(static_cast<size_t>(num_envs * n_agents_), -1);
}

void HeuristicPolicy::act(const float* obs, const uint8_t* avail, int num_envs, int64_t,
                          bool /*explore*/, std::vector<int64_t>& actions) {
  if (targets_.size() != static_cast<size_t>(num_envs * n_agents_)) begin_episodes(num_envs);
  actions.resize(static_cast<size_t>(num_envs * n_agents_));
  for (int r = 0; r < num_envs * n_agents_; ++r)
    actions[static_cast<size_t>(r)] =
        choose(r, r % n_agents_, obs + static_cast<size_t>(r) * obs_dim_,
               avail + static_cast<size_t>(r) * n_actions_);
}

}  // namespace utopia::algos
