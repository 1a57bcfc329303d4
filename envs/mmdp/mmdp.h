// mmdp: the paper's two-agent coordination toy (Fig. 3a).
//
// Each agent walks its own lane I -> S1 -> B -> S2 -> G; B (rebound) and G (goal) are
// shared. Two agents on B after a step are both sent back to their I. G is absorbing.
// Reward -1 a step until both stand on G, then `goal_reward` and the episode ends.
// Optimum: one agent waits one step, both reach G at step 5.
#pragma once

#include <array>

#include "envs/env.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::envs {

struct MmdpOptions {
  double goal_reward = 20.0;  // the paper's (-1, 1) and (-1, 20) variants: 1 or 20
  int episode_limit = 20;
};

MmdpOptions parse_mmdp_options(ConfigReader& config);

class Mmdp final : public Env {
 public:
  enum Node { kInit = 0, kSide1 = 1, kRebound = 2, kSide2 = 3, kGoal = 4, kNumNodes = 5 };
  enum Action { kStay = 0, kForward = 1, kBack = 2 };

  explicit Mmdp(MmdpOptions options = {});
  const EnvSpec& spec() const override { return spec_; }
  void reset(uint64_t seed) override;
  StepResult step(const int64_t* actions) override;
  void write_obs(float* out) const override;
  void write_state(float* out) const override;
  void write_avail_actions(uint8_t* out) const override;
  int episode_step() const override { return t_; }

  int node(int agent) const { return nodes_[agent]; }

 private:
  MmdpOptions options_;
  EnvSpec spec_;
  std::array<int, 2> nodes_{};
  int t_ = 0;
};

}  // namespace utopia::envs
