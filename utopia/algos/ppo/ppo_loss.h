// The PPO losses on one mini-batch (masked means over active agent-steps):
//   policy = -mean(min(r A, clip(r, 1-c, 1+c) A)),  r = exp(logp - logp_old)
//   value  = mean(max(huber(R - V), huber(R - (V_old + clip(V - V_old, -cv, cv)))))
//   entropy = mean(H), approx_kl = mean((r - 1) - log r), clipfrac = mean(|r - 1| > c)
#pragma once

#include <torch/types.h>

#include "utopia/core/metrics.h"

namespace torch::nn {
class Module;
}
namespace torch::optim {
class Optimizer;
}

namespace utopia::distributed {
class Group;
}

namespace utopia::algos {

struct PpoLossInput {
  torch::Tensor log_probs, old_log_probs, advantages, entropy, policy_mask;
  torch::Tensor values, old_values, returns, value_mask;  // in the critic's (normalised) scale
};

struct PpoLossOptions {
  double clip = 0.2;
  double value_clip = 0.2;
  double huber_delta = 10.0;  // 0: squared error
};

struct PpoLosses {
  torch::Tensor policy, value, entropy;     // differentiable
  torch::Tensor policy_count, value_count;  // active samples the means ran over
  double approx_kl = 0, clipfrac = 0;
};

// Huber loss elementwise (0.5 e^2 inside delta), or 0.5 e^2 when delta = 0.
torch::Tensor huber(const torch::Tensor& error, double delta);

PpoLosses ppo_losses(const PpoLossInput& in, const PpoLossOptions& options);

struct PpoStepOptions {
  double entropy_coef = 0.01;
  double value_coef = 1.0;
  double grad_clip = 10.0;  // L2 norm, per network
  // Data parallel: gradients averaged over its ranks, weighted by their samples, so the
  // step is the one on the union of the ranks' mini-batches. Null: one process.
  distributed::Group* group = nullptr;
};

// One gradient step each for the actor (policy - entropy_coef * entropy) and the critic
// (value_coef * value), norms clipped; adds the step's losses and gradient norms to `sums`
// (losses/policy_loss, value_loss, entropy, approx_kl, clipfrac, actor_grad_norm,
// critic_grad_norm).
void ppo_step(const PpoLosses& losses, torch::nn::Module& actor, torch::optim::Optimizer& actor_opt,
              torch::nn::Module& critic, torch::optim::Optimizer& critic_opt,
              const PpoStepOptions& options, MetricRow& sums);

}  // namespace utopia::algos
