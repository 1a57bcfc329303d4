#include "utopia/algos/ppo/masks.h"

#include <torch/torch.h>

#include "utopia/distributed/group.h"

namespace utopia::algos {

torch::Tensor active_agent_mask(const torch::Tensor& avail) {
  const int64_t last = avail.dim() - 1;
  auto dead = avail.select(last, 0).logical_and(avail.sum(last) == 1);
  return dead.logical_not().to(torch::kFloat32);
}

torch::Tensor masked_log_softmax(const torch::Tensor& logits, const torch::Tensor& unavailable) {
  return torch::log_softmax(logits.masked_fill(unavailable, kMaskedLogit), -1);
}

torch::Tensor masked_normalize(const torch::Tensor& x, const torch::Tensor& mask,
                               distributed::Group* group, double min_std) {
  auto floored = [min_std](const torch::Tensor& std) {
    return min_std > 0 ? std.clamp_min(min_std) : std;
  };
  if (group == nullptr) {
    auto count = mask.sum().clamp_min(1.0);
    auto mean = (x * mask).sum() / count;
    auto var = ((x - mean) * mask).pow(2).sum() / count;
    return (x - mean) / (floored(var.sqrt()) + 1e-5);
  }
  // The same two passes over the union of the ranks' elements, in float64 for the sums.
  std::vector<torch::Tensor> sums = {
      torch::stack({(x * mask).sum(), mask.sum()}).to(torch::kFloat64)};
  group->allreduce_sum(sums);
  auto count = sums[0][1].clamp_min(1.0);
  auto mean = (sums[0][0] / count).to(x.scalar_type());
  std::vector<torch::Tensor> squares = {((x - mean) * mask).pow(2).sum().to(torch::kFloat64)};
  group->allreduce_sum(squares);
  auto var = (squares[0] / count).to(x.scalar_type());
  return (x - mean) / (floored(var.sqrt()) + 1e-5);
}

}  // namespace utopia::algos
