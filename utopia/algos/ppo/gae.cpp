#include "utopia/algos/ppo/gae.h"

#include <torch/torch.h>

namespace utopia::algos {

torch::Tensor gae_advantages(const torch::Tensor& rewards, const torch::Tensor& terminated,
                             const torch::Tensor& filled, const torch::Tensor& values, double gamma,
                             double gae_lambda) {
  const int64_t steps = rewards.size(1);
  auto advantages = torch::zeros_like(values.slice(1, 0, steps) + rewards);
  auto next = torch::zeros_like(advantages.select(1, 0));
  for (int64_t t = steps - 1; t >= 0; --t) {
    auto alive = 1 - terminated.select(1, t);
    auto delta =
        rewards.select(1, t) + gamma * values.select(1, t + 1) * alive - values.select(1, t);
    next = (delta + gamma * gae_lambda * alive * next) * filled.select(1, t);
    advantages.select(1, t).copy_(next);
  }
  return advantages;
}

}  // namespace utopia::algos
