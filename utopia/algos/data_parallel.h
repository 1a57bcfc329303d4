// What the learners share to train data-parallel (Algorithm::join): their modules'
// parameters and buffers, taken from rank 0 when they join, and each update's share
// of a batch.
#pragma once

#include <cstdint>
#include <vector>

#include <torch/types.h>

#include "modules/batch_noise.h"

namespace torch::nn {
class Module;
}

namespace utopia::distributed {
class Group;
}

namespace utopia::algos {

// Every parameter and buffer of `modules` (null entries skipped), in order.
std::vector<torch::Tensor> module_state(const std::vector<const torch::nn::Module*>& modules);

// Rank 0's parameters and buffers of `modules` into this rank's.
void take_first_rank_state(distributed::Group& group,
                           const std::vector<const torch::nn::Module*>& modules);

// This rank's part of `total` samples: the parts of all ranks add up to `total` and
// differ by at most one. `total` itself without a group.
int64_t rank_share(int64_t total, const distributed::Group* group);

// This rank's `local_rows` among all ranks' rows, rank 0's first (one collective); the
// whole batch without a group.
modules::RowLayout rank_rows(int64_t local_rows, distributed::Group* group);

}  // namespace utopia::algos
