#include "utopia/algos/mappo/chunking.h"

#include <torch/torch.h>

namespace utopia::algos {

int64_t chunk_count(int64_t steps, int64_t length) { return (steps + length - 1) / length; }

torch::Tensor to_chunks(const torch::Tensor& rows, int64_t length) {
  const int64_t steps = rows.size(1), chunks = chunk_count(steps, length);
  auto sizes = rows.sizes().vec();
  sizes[1] = chunks * length;
  auto padded = torch::zeros(sizes, rows.options());
  padded.slice(1, 0, steps).copy_(rows);
  sizes[0] = rows.size(0) * chunks;
  sizes[1] = length;
  return padded.view(sizes);
}

torch::Tensor chunk_initial_states(const torch::Tensor& states, int64_t length) {
  const int64_t rows = states.size(0), chunks = chunk_count(states.size(1), length);
  auto initial = torch::zeros({rows, chunks, states.size(2)}, states.options());
  if (chunks > 1)
    initial.slice(1, 1, chunks).copy_(states.slice(1, length - 1, (chunks - 1) * length, length));
  return initial.view({1, rows * chunks, states.size(2)});
}

}  // namespace utopia::algos
