// tiger_trap: the paper's illustration (Fig. 1).
//
// Two tigers stand side by side at the start of a corridor: start -> trap -> meat.
// A tiger that steps onto the uncovered trap dies (team reward -1) and its body covers
// the trap; a tiger on the covered trap may walk on to the meat, which ends the
// episode with team reward +10 (a win). Staying still gives 0. Alone the best is to
// stay (return 0); as a team one tiger sacrifices itself (return 9 at step 3).
// Each tiger also sees a bird that hops at random: information irrelevant to the task.
//
// Actions: 0 no-op (the only action of a dead tiger), 1 stay, 2 forward.
#pragma once

#include <array>
#include <random>

#include "envs/env.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::envs {

struct TigerTrapOptions {
  int episode_limit = 10;
  int bird_grid = 5;  // the bird hops on a bird_grid x bird_grid grid
  double meat_reward = 10.0;
  double death_reward = -1.0;
};

TigerTrapOptions parse_tiger_trap_options(ConfigReader& config);

class TigerTrap final : public Env {
 public:
  enum Position { kStart = 0, kTrap = 1, kMeat = 2 };
  enum Action { kNoop = 0, kStay = 1, kForward = 2 };

  explicit TigerTrap(TigerTrapOptions options = {});
  const EnvSpec& spec() const override { return spec_; }
  void reset(uint64_t seed) override;
  StepResult step(const int64_t* actions) override;
  void write_obs(float* out) const override;
  void write_state(float* out) const override;
  void write_avail_actions(uint8_t* out) const override;
  int episode_step() const override { return t_; }

  bool alive(int tiger) const { return alive_[tiger]; }
  int position(int tiger) const { return position_[tiger]; }
  bool trap_covered() const { return trap_covered_; }

 private:
  void write_tiger(float* out, int tiger) const;

  TigerTrapOptions options_;
  EnvSpec spec_;
  std::array<int, 2> position_{};
  std::array<bool, 2> alive_{};
  bool trap_covered_ = false;
  std::array<int, 2> bird_{};
  int t_ = 0;
  std::mt19937_64 rng_;
};

}  // namespace utopia::envs
