// One PPO update: epochs x mini-batches over training units (rows of agents' episodes,
// chunks of them, or imagined trajectories), each mini-batch one gradient step of the
// actor and one of the critic. MAPPO/IPPO and the model-based behaviour phase both
// train through it.
#pragma once

#include <cstdint>
#include <functional>
#include <vector>

#include <torch/types.h>

#include "modules/policy_net.h"
#include "utopia/algos/ppo/ppo_loss.h"
#include "utopia/algos/ppo/ppo_options.h"
#include "utopia/core/metrics.h"

namespace torch::optim {
class Optimizer;
}

namespace utopia::algos {

// Everything one update trains on; dimension 0 indexes the units a mini-batch picks.
// Per-step tensors are [U, T, ...] where "..." is empty (one agent per unit) or the
// agents (all agents of a unit in one forward).
struct PpoData {
  torch::Tensor actor_inputs;   // [U, T, ..., in]
  torch::Tensor actor_h0;       // [1, U, hidden] of a recurrent actor; undefined for an MLP
  torch::Tensor unavailable;    // [U, T, ..., A] bool
  torch::Tensor actions;        // [U, T, ...] int64
  torch::Tensor old_log_probs;  // [U, T, ...]; undefined: the current policy's (REINFORCE)
  torch::Tensor advantages;     // [U, T, ...] normalised
  torch::Tensor policy_mask;    // [U, T, ...] 1 for active agent-steps
  torch::Tensor critic_inputs;  // [U, T, in]
  torch::Tensor critic_h0;      // as actor_h0
  torch::Tensor old_values;     // [U, T] in the critic's scale
  torch::Tensor returns;        // [U, T] in the critic's scale
  torch::Tensor value_mask;     // [U, T]
};

struct PpoUpdateOptions {
  int64_t epochs = 1;
  PpoLossOptions loss;
  PpoStepOptions step;
  // > 0: the update ends before the first gradient step whose mini-batch's approx_kl (to
  // the old policy, over the ranks' samples when data parallel) exceeds it, so one update
  // moves the policy by about this much at most (Stable-Baselines3's target_kl, without its
  // 1.5 factor). 0: every epoch runs.
  double target_kl = 0;
};

PpoLossOptions ppo_loss_options(const PpoOptions& options);
// Every parameter group's Adam learning rate, and the first group's.
void set_learning_rate(torch::optim::Optimizer& optimizer, double lr);
double learning_rate(torch::optim::Optimizer& optimizer);
// The entropy coefficient is the schedule's at `env_steps` (entropy_coef_at).
PpoStepOptions ppo_step_options(const PpoOptions& options, int64_t env_steps);

// The units of each mini-batch of one epoch (index tensors into dimension 0). Each
// learner keeps the shuffle it draws from its own generator.
using MiniBatchPlan = std::function<std::vector<torch::Tensor>(int64_t epoch)>;

// Runs the update and returns the mean over its gradient steps of the scalars
// ppo_step() reports (empty when no step was made); with a target_kl, also
// losses/gradient_steps, the steps made (epochs x mini-batches when none stopped it).
MetricRow ppo_update(const PpoData& data, modules::PolicyNet& actor,
                     torch::optim::Optimizer& actor_optimizer, modules::PolicyNet& critic,
                     torch::optim::Optimizer& critic_optimizer, const PpoUpdateOptions& options,
                     const MiniBatchPlan& mini_batches);

}  // namespace utopia::algos
