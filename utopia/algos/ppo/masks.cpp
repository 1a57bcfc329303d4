#include "utopia/algos/ppo/masks.h"

#include <torch/torch.h>

namespace utopia::algos {

torch::Tensor active_agent_mask(const torch::Tensor& avail) {
  const int64_t last = avail.dim() - 1;
  auto dead = avail.select(last, 0).logical_and(avail.sum(last) == 1);
  return dead.logical_not().to(torch::kFloat32);
}

torch::Tensor masked_log_softmax(const torch::Tensor& logits, const torch::Tensor& unavailable) {
  return torch::log_softmax(logits.masked_fill(unavailable, kMaskedLogit), -1);
}

torch::Tensor masked_normalize(const torch::Tensor& x, const torch::Tensor& mask) {
  auto count = mask.sum().clamp_min(1.0);
  auto mean = (x * mask).sum() / count;
  auto var = ((x - mean) * mask).pow(2).sum() / count;
  return (x - mean) / (var.sqrt() + 1e-5);
}

}  // namespace utopia::algos
