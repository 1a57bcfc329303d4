// Recurrent training on chunks of episodes (the MAPPO code's data_chunk_length): each
// row (one agent's episode) is cut into chunks of L steps, and each chunk's GRU starts
// from the state the acting parameters reached at its first step, so a chunk trains
// on the same hidden states the policy acted with while back-propagating through L
// steps only.
#pragma once

#include <cstdint>

#include <torch/types.h>

namespace utopia::algos {

// Chunks of `length` steps that cover `steps`: ceil(steps / length).
int64_t chunk_count(int64_t steps, int64_t length);

// [R, T, ...] -> [R*C, L, ...], C = chunk_count(T, L); row r's chunk c lands at r*C + c,
// and the last chunk is padded with zeros (masked out of the losses).
torch::Tensor to_chunks(const torch::Tensor& rows, int64_t length);

// GRU states after every step [R, T, H] -> each chunk's initial state [1, R*C, H]: zeros
// for a row's first chunk, else the state after the previous chunk's last step.
torch::Tensor chunk_initial_states(const torch::Tensor& states, int64_t length);

}  // namespace utopia::algos
