// TD(lambda) targets over padded episode batches (PyMARL2's build_td_lambda_targets),
// computed backwards from the end:
//   G_T = Qbar_T * (1 - any terminated)
//   G_t = lambda gamma G_{t+1} + filled_t (r_t + (1 - lambda) gamma Qbar_{t+1} (1 - term_t))
// lambda = 0 gives the one-step target r_t + gamma Qbar_{t+1} (1 - term_t).
#pragma once

#include <torch/types.h>

namespace utopia::algos {

// rewards, terminated, filled [B, T]; target_qs [B, T+1] -> targets [B, T]
torch::Tensor td_lambda_targets(const torch::Tensor& rewards, const torch::Tensor& terminated,
                                const torch::Tensor& filled, const torch::Tensor& target_qs,
                                double gamma, double td_lambda);

}  // namespace utopia::algos
