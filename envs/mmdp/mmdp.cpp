#include "envs/mmdp/mmdp.h"

#include <algorithm>

#include "utopia/core/config.h"

namespace utopia::envs {

MmdpOptions parse_mmdp_options(ConfigReader& config) {
  MmdpOptions o;
  o.goal_reward = static_cast<double>(config.integer_choice("goal_reward", 20, {1, 20}));
  o.episode_limit = static_cast<int>(config.integer("episode_limit", o.episode_limit, 5, 10000));
  return o;
}

Mmdp::Mmdp(MmdpOptions options) : options_(options) {
  spec_.name = "mmdp";
  spec_.n_agents = 2;
  spec_.n_actions = 3;
  spec_.episode_limit = options_.episode_limit;
  static const char* kNodeNames[] = {"I", "S1", "B", "S2", "G"};
  for (const char* who : {"own", "mate"})
    for (const char* n : kNodeNames) spec_.obs_features.push_back(std::string(who) + "_at_" + n);
  spec_.obs_features.push_back("time");
  for (int agent = 0; agent < 2; ++agent)
    for (const char* n : kNodeNames)
      spec_.state_features.push_back("agent" + std::to_string(agent) + "_at_" + n);
  spec_.state_features.push_back("time");
  spec_.obs_dim = static_cast<int>(spec_.obs_features.size());
  spec_.state_dim = static_cast<int>(spec_.state_features.size());
  spec_.reports_end_step = true;
  spec_.optimal_end_step = 5;  // one agent waits a step at S1, both reach G at step 5
}

void Mmdp::reset(uint64_t /*seed: the task is deterministic*/) {
  nodes_ = {kInit, kInit};
  t_ = 0;
}

StepResult Mmdp::step(const int64_t* actions) {
  check_actions(*this, actions);
  for (int i = 0; i < 2; ++i) {
    int& n = nodes_[i];
    if (n == kGoal) continue;  // absorbing
    if (actions[i] == kForward) n = n + 1;
    if (actions[i] == kBack) n = std::max(0, n - 1);
  }
  if (nodes_[0] == kRebound && nodes_[1] == kRebound) nodes_ = {kInit, kInit};
  ++t_;
  StepResult r;
  bool both_at_goal = nodes_[0] == kGoal && nodes_[1] == kGoal;
  r.reward = both_at_goal ? static_cast<float>(options_.goal_reward) : -1.0f;
  r.terminated = both_at_goal;
  r.won = both_at_goal;
  r.truncated = !both_at_goal && t_ >= options_.episode_limit;
  return r;
}

void Mmdp::write_obs(float* out) const {
  float time = static_cast<float>(t_) / static_cast<float>(options_.episode_limit);
  for (int i = 0; i < 2; ++i) {
    float* row = out + i * spec_.obs_dim;
    std::fill(row, row + spec_.obs_dim, 0.0f);
    row[nodes_[i]] = 1.0f;
    row[kNumNodes + nodes_[1 - i]] = 1.0f;
    row[2 * kNumNodes] = time;
  }
}

void Mmdp::write_state(float* out) const {
  std::fill(out, out + spec_.state_dim, 0.0f);
  out[nodes_[0]] = 1.0f;
  out[kNumNodes + nodes_[1]] = 1.0f;
  out[2 * kNumNodes] = static_cast<float>(t_) / static_cast<float>(options_.episode_limit);
}

void Mmdp::write_avail_actions(uint8_t* out) const {
  std::fill(out, out + spec_.n_agents * spec_.n_actions, uint8_t{1});
}

}  // namespace utopia::envs
