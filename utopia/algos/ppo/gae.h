// Generalised advantage estimation over padded episode batches, backwards in time:
//   delta_t = r_t + gamma V_{t+1} (1 - term_t) - V_t
//   A_t     = delta_t + gamma lambda (1 - term_t) A_{t+1}, and 0 on padding.
// A step cut by the time limit is not terminal, so it bootstraps from V_{t+1}.
// Extra trailing dimensions (agents) broadcast.
#pragma once

#include <torch/types.h>

namespace utopia::algos {

// rewards, terminated, filled [B, T, ...]; values [B, T+1, ...] -> advantages [B, T, ...]
torch::Tensor gae_advantages(const torch::Tensor& rewards, const torch::Tensor& terminated,
                             const torch::Tensor& filled, const torch::Tensor& values, double gamma,
                             double gae_lambda);

}  // namespace utopia::algos
