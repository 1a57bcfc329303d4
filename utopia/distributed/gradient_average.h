// Synchronous data parallelism by hand (LibTorch has no C++ DDP wrapper): after each
// backward pass, the gradients are flattened into buckets, summed over the group and
// written back as the group's weighted mean, so every rank's optimiser takes the same
// step and the ranks' parameters stay identical.
#pragma once

#include <vector>

#include <torch/types.h>

namespace utopia::distributed {

class Group;

// Replaces each parameter's gradient by sum_r w_r g_r / sum_r w_r over the ranks, where
// g_r is rank r's gradient of its own mean loss and w_r (`weight`) the number of samples
// that mean ran over. With w_r the mask count of a masked mean, the result is the gradient
// of the mean over the union of all ranks' samples, as one process holding them all would
// compute it; a rank with no samples passes weight 0 (its gradient is ignored). A
// parameter without a gradient counts as a zero one. No-op when `group` is null.
//
// Not overlapped with the backward pass: that takes a hook per parameter and a
// communication thread launching buckets in one fixed order on every rank, and with
// one LibTorch thread per rank on 2 cores there is no idle core for it (README).
void average_gradients(Group* group, const std::vector<torch::Tensor>& parameters,
                       double weight = 1.0);

// Networks stepped together (an actor and its critic), each with its own sample count:
// one collective for all of them (each collective waits for the slowest rank).
struct GradientShare {
  std::vector<torch::Tensor> parameters;
  double weight = 1.0;
};
void average_gradients(Group* group, const std::vector<GradientShare>& shares);

// Rank 0's values of `tensors` (parameters, buffers) into every rank's, in place.
void broadcast_from_first(Group* group, const std::vector<torch::Tensor>& tensors);

// Floats per gradient bucket (16 MiB): bounds the copy a collective holds at once.
constexpr int64_t kBucketFloats = int64_t{1} << 22;

}  // namespace utopia::distributed
