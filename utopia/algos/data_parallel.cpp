#include "utopia/algos/data_parallel.h"

#include <torch/torch.h>

#include "utopia/distributed/gradient_average.h"
#include "utopia/distributed/group.h"

namespace utopia::algos {

std::vector<torch::Tensor> module_state(const std::vector<const torch::nn::Module*>& modules) {
  std::vector<torch::Tensor> out;
  for (const torch::nn::Module* m : modules) {
    if (m == nullptr) continue;
    for (const auto& p : m->parameters()) out.push_back(p);
    for (const auto& b : m->buffers()) out.push_back(b);
  }
  return out;
}

void take_first_rank_state(distributed::Group& group,
                           const std::vector<const torch::nn::Module*>& modules) {
  distributed::broadcast_from_first(&group, module_state(modules));
}

int64_t rank_share(int64_t total, const distributed::Group* group) {
  if (group == nullptr) return total;
  const int64_t r = group->rank(), w = group->size();
  return total * (r + 1) / w - total * r / w;
}

modules::RowLayout rank_rows(int64_t local_rows, distributed::Group* group) {
  if (group == nullptr) return {};
  std::vector<torch::Tensor> counts = {torch::zeros({group->size()}, torch::kInt64)};
  counts[0][group->rank()] = local_rows;
  group->allreduce_sum(counts);
  const int64_t offset = counts[0].slice(0, 0, group->rank()).sum().item<int64_t>();
  return modules::RowLayout::span(offset, local_rows, counts[0].sum().item<int64_t>());
}

}  // namespace utopia::algos
