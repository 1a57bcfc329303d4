#include "envs/tiger_trap/tiger_trap.h"

#include <algorithm>

#include "utopia/core/config.h"

namespace utopia::envs {

TigerTrapOptions parse_tiger_trap_options(ConfigReader& config) {
  TigerTrapOptions o;
  o.episode_limit = static_cast<int>(config.integer("episode_limit", o.episode_limit, 3, 10000));
  o.bird_grid = static_cast<int>(config.integer("bird_grid", o.bird_grid, 2, 1000));
  o.meat_reward = config.real("meat_reward", o.meat_reward, 0.0);
  o.death_reward = config.real("death_reward", o.death_reward, -1e6, 0.0);
  return o;
}

TigerTrap::TigerTrap(TigerTrapOptions options) : options_(options) {
  spec_.name = "tiger_trap";
  spec_.n_agents = 2;
  spec_.n_actions = 3;
  spec_.episode_limit = options_.episode_limit;
  spec_.obs_features = {"own_at_start", "own_on_trap",   "own_alive",    "meat_distance",
                        "trap_covered", "mate_at_start", "mate_on_trap", "mate_alive",
                        "bird_x",       "bird_y"};
  spec_.state_features = {
      "tiger0_at_start", "tiger0_on_trap", "tiger0_alive", "tiger1_at_start", "tiger1_on_trap",
      "tiger1_alive",    "trap_covered",   "bird_x",       "bird_y",          "time"};
  spec_.obs_dim = static_cast<int>(spec_.obs_features.size());
  spec_.state_dim = static_cast<int>(spec_.state_features.size());
  spec_.reports_win = true;
}

void TigerTrap::reset(uint64_t seed) {
  rng_.seed(seed);
  position_ = {kStart, kStart};
  alive_ = {true, true};
  trap_covered_ = false;
  std::uniform_int_distribution<int> cell(0, options_.bird_grid - 1);
  bird_ = {cell(rng_), cell(rng_)};
  t_ = 0;
}

StepResult TigerTrap::step(const int64_t* actions) {
  check_actions(*this, actions);
  StepResult r;
  // Tigers stepping onto the uncovered trap in the same step all die.
  bool trap_was_covered = trap_covered_;
  for (int i = 0; i < 2; ++i) {
    if (!alive_[i] || actions[i] != kForward) continue;
    if (position_[i] == kStart) {
      position_[i] = kTrap;
      if (!trap_was_covered) {
        alive_[i] = false;
        trap_covered_ = true;
        r.reward += static_cast<float>(options_.death_reward);
      }
    } else if (position_[i] == kTrap) {
      position_[i] = kMeat;
      r.won = true;
    }
  }
  if (r.won) r.reward += static_cast<float>(options_.meat_reward);

  // The bird hops to a neighbouring cell (or stays), whatever the tigers do.
  static constexpr int kHops[5][2] = {{0, 0}, {1, 0}, {-1, 0}, {0, 1}, {0, -1}};
  const auto& hop = kHops[std::uniform_int_distribution<int>(0, 4)(rng_)];
  for (int d = 0; d < 2; ++d) bird_[d] = std::clamp(bird_[d] + hop[d], 0, options_.bird_grid - 1);

  ++t_;
  r.terminated = r.won || (!alive_[0] && !alive_[1]);
  r.truncated = !r.terminated && t_ >= options_.episode_limit;
  return r;
}

void TigerTrap::write_tiger(float* out, int tiger) const {
  bool alive = alive_[tiger];
  out[0] = alive && position_[tiger] == kStart ? 1.0f : 0.0f;
  out[1] = alive && position_[tiger] == kTrap ? 1.0f : 0.0f;
  out[2] = alive ? 1.0f : 0.0f;
}

void TigerTrap::write_obs(float* out) const {
  float bird_scale = 1.0f / static_cast<float>(options_.bird_grid - 1);
  for (int i = 0; i < 2; ++i) {
    float* row = out + i * spec_.obs_dim;
    std::fill(row, row + spec_.obs_dim, 0.0f);
    if (!alive_[i]) continue;  // a dead tiger sees nothing (as in SMAC)
    write_tiger(row, i);
    row[3] = static_cast<float>(kMeat - position_[i]) / 2.0f;
    row[4] = trap_covered_ ? 1.0f : 0.0f;
    write_tiger(row + 5, 1 - i);
    row[8] = static_cast<float>(bird_[0]) * bird_scale;
    row[9] = static_cast<float>(bird_[1]) * bird_scale;
  }
}

void TigerTrap::write_state(float* out) const {
  write_tiger(out, 0);
  write_tiger(out + 3, 1);
  float bird_scale = 1.0f / static_cast<float>(options_.bird_grid - 1);
  out[6] = trap_covered_ ? 1.0f : 0.0f;
  out[7] = static_cast<float>(bird_[0]) * bird_scale;
  out[8] = static_cast<float>(bird_[1]) * bird_scale;
  out[9] = static_cast<float>(t_) / static_cast<float>(options_.episode_limit);
}

void TigerTrap::write_avail_actions(uint8_t* out) const {
  for (int i = 0; i < 2; ++i) {
    uint8_t* row = out + i * spec_.n_actions;
    row[kNoop] = alive_[i] ? 0 : 1;
    row[kStay] = alive_[i] ? 1 : 0;
    row[kForward] = alive_[i] ? 1 : 0;
  }
}

}  // namespace utopia::envs
