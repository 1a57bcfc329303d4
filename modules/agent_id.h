// One-hot agent ids, the one way every learner appends "which agent am I" to a
// per-agent input (shared networks across agents need it).
#pragma once

#include <cstdint>

#include <torch/types.h>

namespace utopia::modules {

// [leading..., n_agents, n_agents]: row i is the one-hot id of agent i (an expanded view).
torch::Tensor agent_id_one_hot(at::IntArrayRef leading, int64_t n_agents);

// per_agent [..., N, F] -> [..., N, F + N], the id after the features.
torch::Tensor append_agent_id(const torch::Tensor& per_agent);

}  // namespace utopia::modules
