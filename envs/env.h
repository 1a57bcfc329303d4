// The interface every environment implements (SMAC/PyMARL style, no LibTorch).
//
// An env writes its observations, state and available actions into buffers it is
// handed, so a vectorised runner can lay many copies side by side without copies.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace utopia::envs {

struct EnvSpec {
  std::string name;
  int n_agents = 0;
  int obs_dim = 0;    // per agent
  int state_dim = 0;  // global
  int n_actions = 0;  // per agent, same for all agents
  int episode_limit = 0;
  std::vector<std::string> obs_features;    // obs_dim names
  std::vector<std::string> state_features;  // state_dim names
  std::vector<int> noise_obs_features;      // obs indices added by noise wrappers
  bool reports_win = false;                 // episodes end in a win or not (tiger_trap, SMAC)
  bool reports_end_step = false;  // the step an episode ends at is the task's metric (mmdp)
  int optimal_end_step = 0;       // the best end step reachable, when known (mmdp: 5)
  std::vector<std::string> agent_unit_types;  // per agent, for unit-based envs (smacsim)
};

struct StepResult {
  float reward = 0.0f;      // team reward
  bool terminated = false;  // the episode ended inside the task
  bool truncated = false;   // the episode limit was reached
  bool won = false;
};

class Env {
 public:
  virtual ~Env() = default;
  virtual const EnvSpec& spec() const = 0;
  // Starts an episode; everything random in it derives from `seed`.
  virtual void reset(uint64_t seed) = 0;
  // `actions` holds n_agents indices. Throws InvalidActionError for an action out of
  // range or unavailable, naming the agent and its available set.
  virtual StepResult step(const int64_t* actions) = 0;
  virtual void write_obs(float* out) const = 0;              // n_agents x obs_dim
  virtual void write_state(float* out) const = 0;            // state_dim
  virtual void write_avail_actions(uint8_t* out) const = 0;  // n_agents x n_actions, 0/1
  // Steps taken in the current episode.
  virtual int episode_step() const = 0;
  // The env under any wrappers (this env itself when it wraps nothing): what a viewer
  // reads the world's state from while it steps the wrapped env.
  virtual const Env& innermost() const { return *this; }

  // Split-phase reset and step, for envs that run in another process: begin_*() sends
  // the request and returns, finish_*() waits for the reply. VectorEnv begins every
  // copy's request before it finishes any, so child processes work concurrently. An
  // in-process env need not override them: the defaults do the work in begin_*().
  virtual void begin_reset(uint64_t seed) { reset(seed); }
  virtual void finish_reset() {}
  virtual void begin_step(const int64_t* actions) { begun_step_ = step(actions); }
  virtual StepResult finish_step() { return begun_step_; }

 private:
  StepResult begun_step_;
};

// The observation's feature groups: "task" (the env's own features), then one group per
// noise-feature name with its trailing digits dropped ("distractor3" -> "distractor"), in
// order of first appearance. inspect-filter and the learners' split diagnostics use them.
struct ObsFeatureGroup {
  std::string name;
  std::vector<int64_t> features;  // obs indices
};
std::vector<ObsFeatureGroup> obs_feature_groups(const EnvSpec& spec);

// The entity each observation feature describes: an env feature's entity is its name up to
// the first '_' ("enemy0_dist" -> "enemy0", "own_at_S1" -> "own", "move_north" -> "move",
// "time" -> itself); a feature a wrapper added, or one without a name, is an entity of its
// own. Returns per feature its entity's index, numbered in order of first appearance. The
// guided split can share one decision over an entity's features (guidance.split_tying).
std::vector<int64_t> obs_feature_entities(const EnvSpec& spec);

// Builds one fresh copy of a configured env.
using EnvMaker = std::function<std::unique_ptr<Env>()>;

// Throws InvalidActionError unless every action is in range and available.
void check_actions(const Env& env, const int64_t* actions);
// Same, against an availability table the env already holds (n_agents x n_actions).
void check_actions(const Env& env, const int64_t* actions, const uint8_t* avail);

}  // namespace utopia::envs
