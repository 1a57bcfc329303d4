// smacsim: a simulator of SMAC's micro-management battles with SMAC's interface.
//
// Interface (oxwhirl/smac starcraft2.py): n_actions = 6 + n_enemies (0 no-op, 1 stop,
// 2-5 move N/S/E/W by 2, 6+j attack enemy j, or heal ally j for a medivac); SMAC's
// availability rules, observation and state layouts and normalisations, shaped
// reward (scaled so a perfect episode returns about 20), win/defeat/draw/timeout rules.
//
// Simulation: continuous 2-D positions on the map's pathable cells; 8 game loops of
// 1/16 game second per agent step. Each loop: the enemy AI chooses targets, every
// unit fires (if its target is in range and its cooldown is ready) or moves, all
// damage of the loop lands at once, overlapping units are pushed apart, shields,
// zerg health and medivac energy regenerate.
//
// The enemy (SC2's built-in AI, approximated): one attack-move toward the allies,
// then auto-targeting: combat units before medivacs, nearest first, within a scan
// range of max(5, weapon range); retaliation against an attacker while the current
// target is out of range; chasing a target while it stays within sight.
// Allies are passive, as SMAC's "_RL" units: they act only on orders.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "envs/env.h"
#include "envs/smacsim/maps.h"
#include "utopia/core/rng.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::envs::smacsim {

// SMAC's env options with SMAC's defaults, plus smacsim's own.
struct SmacsimOptions {
  std::string map = "3m";
  int episode_limit = 0;            // 0: the map's
  bool continuing_episode = false;  // SMAC: a timeout ends the episode as terminal
  bool obs_all_health = true;
  bool obs_own_health = true;
  bool obs_last_action = false;
  bool obs_timestep_number = false;
  bool obs_instead_of_state = false;
  bool state_last_action = true;
  bool state_timestep_number = false;
  bool reward_sparse = false;
  bool reward_only_positive = true;
  double reward_death_value = 10;
  double reward_win = 200;
  double reward_defeat = 0;
  double reward_negative_scale = 0.5;
  bool reward_scale = true;
  double reward_scale_rate = 20;
  // SMAC's heuristic_ai: the env ignores the agents' actions and plays SMAC's scripted
  // policy with SC2 attack orders (each agent keeps attacking the enemy that was nearest
  // when it chose, walking into range; a medivac heals the nearest damaged ally);
  // heuristic_rest: where the attack is not an available action, move toward the target.
  bool heuristic_ai = false;
  bool heuristic_rest = false;
  // smacsim: SC2's random attack delay, uniform in [-1, n] game loops added to each
  // weapon cooldown (SC2: -0.0625 to +0.125 game s, i.e. n = 2); 0 turns it off. The
  // only randomness besides spawn_jitter.
  int cooldown_jitter_loops = 2;
  float spawn_jitter = 0.0f;  // uniform +- offset of spawn positions
  // Game loops any unit waits before its first shot at a new target: the attack's
  // wind-up (SC2's weapon damage point), replayed on every change of target. 1 loop
  // (1/16 s) approximates it (unconfirmed); the scripted benchmarks are sensitive to it.
  int target_switch_delay_loops = 1;
};

SmacsimOptions parse_smacsim_options(ConfigReader& config);

struct Unit {
  UnitType type;
  const UnitStats* stats;
  bool ally;
  int type_index;  // one-hot index on the map's type list, -1 without type bits
  float x, y;
  float health, shield, energy;
  float cooldown;  // game loops until the weapon is ready
  float loops_since_damage;
  bool alive;
  // Current order.
  enum Order : uint8_t { kIdle, kStop, kMove, kAttack, kHeal, kAttackMove } order;
  int target;  // index into units(), -1 for none
  float goal_x, goal_y;
  int last_attacker;
};

class Smacsim final : public Env {
 public:
  explicit Smacsim(SmacsimOptions options = {});

  const EnvSpec& spec() const override { return spec_; }
  void reset(uint64_t seed) override;
  StepResult step(const int64_t* actions) override;
  void write_obs(float* out) const override;
  void write_state(float* out) const override;
  void write_avail_actions(uint8_t* out) const override;
  int episode_step() const override { return t_; }

  // Inspection (tests, rendering, heuristics).
  const std::vector<Unit>& units() const { return units_; }  // allies first, then enemies
  std::vector<Unit>& mutable_units() { return units_; }      // scripted test scenarios
  int n_agents() const { return n_agents_; }
  int n_enemies() const { return n_enemies_; }
  const MapInfo& map() const { return *map_; }
  double max_reward() const { return max_reward_; }
  int dead_allies() const;
  int dead_enemies() const;
  bool pathable(float x, float y) const;
  // Advances the simulation by one game loop without new orders (tests).
  void run_loop();
  // Recomputes cached availability after tests edit units.
  void invalidate() { avail_dirty_ = true; }

 private:
  void build_spec();
  void spawn();
  void update_avail() const;
  void enemy_ai(int i);
  void choose_enemy_target(int i);
  void delay_first_shot(Unit& u) const;
  void heal(int i);
  void act(int i);
  void fire(int i, int target);
  void deal_damage(int target, float amount_per_hit, int hits, int attacker);
  void move_towards(int i, float gx, float gy, float stop_distance);
  void separate();
  void regenerate(Unit& u);  // one loop of cooldown, shield, health and energy
  bool can_move(const Unit& u, int direction) const;
  float gap(const Unit& a, const Unit& b) const;
  bool within(const Unit& a, const Unit& b, float reach) const;
  int game_end_code() const;  // 1 won, -1 lost, 0 draw (both sides empty), 2 running
  bool only_medivacs_left(bool ally) const;
  void write_agent_obs(int agent, float* out) const;
  int64_t heuristic_order(int agent);  // sets the agent's order; returns SMAC's action number

  SmacsimOptions options_;
  const MapInfo* map_;
  EnvSpec spec_;
  std::array<bool, kMapSize * kMapSize> pathing_{};
  // The grid again inside a blocked border of kBorder cells, index
  // [(x + kBorder) * kPaddedSize + y + kBorder]: every point a move (0.2) or a push (at
  // most a radius sum, 2) can reach from a unit on the map lies inside it, so the
  // per-loop tests need no bounds checks.
  static constexpr int kBorder = 4, kPaddedSize = kMapSize + 2 * kBorder;
  std::array<bool, kPaddedSize * kPaddedSize> padded_pathing_{};
  bool pathable_near(float x, float y) const {
    return padded_pathing_[static_cast<size_t>(static_cast<int>(x + kBorder) * kPaddedSize +
                                               static_cast<int>(y + kBorder))];
  }
  int n_agents_ = 0, n_enemies_ = 0, n_actions_ = 0;
  int enemy_feats_ = 0, ally_feats_ = 0, own_feats_ = 0;
  int episode_limit_ = 0;
  bool ally_shields_ = false, enemy_shields_ = false;
  bool mmm_rules_ = false;  // SMAC's medivac win/loss rules on MMM maps
  double max_reward_ = 0;
  float largest_contact_ = 0;  // the largest radius sum of two units on the map

  std::vector<Unit> units_;
  std::vector<Unit> spawn_template_;  // the units at the start of an episode
  std::vector<float> previous_hp_;    // health + shield at the start of the step
  std::vector<uint8_t> death_counted_;
  std::vector<int64_t> last_actions_;
  std::vector<int> heuristic_targets_;  // heuristic_ai: unit index per agent, -1 for none
  struct Hit {
    int target;
    float per_hit;
    int hits;
    int attacker;
  };
  std::vector<Hit> hits_;
  std::vector<float> move_x_, move_y_;
  std::vector<uint8_t> moved_;  // this loop
  mutable std::vector<uint8_t> avail_;
  mutable bool avail_dirty_ = true;
  int t_ = 0;
  bool ended_ = false;
  SplitMix64Stream rng_;
};

}  // namespace utopia::envs::smacsim
