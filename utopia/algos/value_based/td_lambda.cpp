#include "utopia/algos/value_based/td_lambda.h"

#include <torch/torch.h>

namespace utopia::algos {

torch::Tensor td_lambda_targets(const torch::Tensor& rewards, const torch::Tensor& terminated,
                                const torch::Tensor& filled, const torch::Tensor& target_qs,
                                double gamma, double td_lambda) {
  const int64_t steps = rewards.size(1);
  auto ret = torch::zeros_like(target_qs);
  ret.select(1, steps).copy_(target_qs.select(1, steps) * (1 - terminated.sum(1)).clamp_min(0));
  for (int64_t t = steps - 1; t >= 0; --t) {
    ret.select(1, t).copy_(
        td_lambda * gamma * ret.select(1, t + 1) +
        filled.select(1, t) *
            (rewards.select(1, t) +
             (1 - td_lambda) * gamma * target_qs.select(1, t + 1) * (1 - terminated.select(1, t))));
  }
  return ret.slice(1, 0, steps);
}

}  // namespace utopia::algos
