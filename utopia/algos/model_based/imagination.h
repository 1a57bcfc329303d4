// Imagined rollouts for behaviour learning (section 5 of the design): from a batch of
// posterior model states, roll the RSSM prior forward under the current shared
// policy. Every step decodes each agent's purified observation, masks the policy by
// the predicted available actions, samples the joint action, and predicts reward and
// continuation. A trajectory ends at the first step whose predicted continuation
// is below 0.5 (it is terminal there) or at the horizon (a truncation: bootstrapped).
#pragma once

#include <cstdint>

#include <torch/types.h>

#include "modules/batch_noise.h"
#include "modules/policy_net.h"
#include "utopia/algos/model_based/world_model.h"

namespace utopia::algos {

struct ImaginationStart {
  torch::Tensor deter;        // [S, deter]
  torch::Tensor stoch;        // [S, stoch]
  torch::Tensor prev_action;  // [S, N, A] one-hot (zeros at an episode's first step)
  // The real episode's discounted reward over the `horizon` steps from each start (the
  // diagnostic the imagined return is set against; zero past the episode's end).
  torch::Tensor real_return;  // [S]
  modules::RowLayout layout;  // where the starts sit among all ranks' (data parallel)
};

struct ImaginedBatch {
  torch::Tensor features;  // [S, H+1, F] model states (the critic's input)
  // [S, H, N, O+N] decoded observation and agent id ([S, H, N, O+A+N] with the previous
  // action between them, ImaginationOptions::last_action)
  torch::Tensor actor_inputs;
  torch::Tensor unavailable;  // [S, H, N, A] bool, predicted unavailable actions
  torch::Tensor actions;      // [S, H, N] int64
  torch::Tensor log_probs;    // [S, H, N] of the sampled actions under the acting policy
  torch::Tensor reward;       // [S, H]
  torch::Tensor terminated;   // [S, H] 1 where the step ends the episode
  torch::Tensor alive;        // [S, H] 1 for steps inside the trajectory
};

struct ImaginationOptions {
  int64_t horizon = 15;
  double avail_threshold = 0.5;
  bool last_action = false;  // the actor's input holds each agent's previous action
};

// Discounted sums over a window: reward [B, L] -> [B, L+1] with out[:, t] =
// sum_{k < horizon} gamma^k reward[:, t + k] (zero past L). Mask the reward first
// (filled steps, imagined steps still alive).
torch::Tensor truncated_returns(const torch::Tensor& reward, double gamma, int64_t horizon);

ImaginedBatch imagine(WorldModel& world_model, modules::PolicyNet& actor,
                      const ImaginationStart& start, const ImaginationOptions& options,
                      const modules::BatchNoise& noise);

}  // namespace utopia::algos
