// Masks shared by the policy-gradient learners: which agents act, which actions are
// blocked, and normalisation over the active steps only.
#pragma once

#include <torch/types.h>

namespace utopia::distributed {
class Group;
}

namespace utopia::algos {

// The logit given to unavailable actions before a softmax (exp underflows to 0).
constexpr double kMaskedLogit = -1e10;

// 1 where an agent is alive: avail [..., n_actions] (bool) -> [...] float. Dead means the
// no-op (action 0) is its only available action, SMAC's rule for dead agents.
torch::Tensor active_agent_mask(const torch::Tensor& avail);

// log_softmax over the last dimension with `unavailable` (bool, same shape) masked out.
torch::Tensor masked_log_softmax(const torch::Tensor& logits, const torch::Tensor& unavailable);

// (x - mean) / (max(std, min_std) + 1e-5), mean and std over the elements where mask is 1
// (PPO's advantage normalisation over active agent-steps). With a group, mean and std are
// those of all its ranks' elements together. A floor min_std > 0 keeps a batch whose
// spread is below it from being scaled up (0: none, the plain standardisation).
torch::Tensor masked_normalize(const torch::Tensor& x, const torch::Tensor& mask,
                               distributed::Group* group = nullptr, double min_std = 0.0);

}  // namespace utopia::algos
