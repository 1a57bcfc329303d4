#include "utopia/algos/model_based/sequence_chunks.h"

#include <algorithm>

#include <torch/torch.h>

namespace utopia::algos {

int64_t chunk_offset(int64_t episode_steps, int64_t length, std::mt19937_64& rng) {
  if (episode_steps <= length) return 0;
  std::uniform_int_distribution<int64_t> start(0, episode_steps - 1);
  return std::min(start(rng), episode_steps - length);
}

torch::Tensor cut_sequences(const torch::Tensor& x, const torch::Tensor& offsets, int64_t len) {
  if (!x.defined()) return x;
  const int64_t b = x.size(0), width = x.size(1);
  auto rows = torch::arange(b, torch::kInt64).unsqueeze(1) * width + offsets.unsqueeze(1) +
              torch::arange(len, torch::kInt64).unsqueeze(0);
  auto sizes = x.sizes().vec();
  sizes[1] = len;
  return x.flatten(0, 1).index_select(0, rows.flatten()).view(sizes);
}

}  // namespace utopia::algos
