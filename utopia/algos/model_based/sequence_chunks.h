// Chunks of replayed episodes for world-model training (WorldModelConfig::sequence_length).
#pragma once

#include <cstdint>
#include <random>

#include <torch/types.h>

namespace utopia::algos {

// Where a chunk of `length` steps starts in an episode of `episode_steps` steps: 0 when the
// episode fits; else uniform over the episode's steps, clipped to episode_steps - length,
// so the last step is in the chunk with probability length / episode_steps, as every
// other step is (about). Draws from `rng` only when the episode does not fit.
int64_t chunk_offset(int64_t episode_steps, int64_t length, std::mt19937_64& rng);

// x [B, W, ...] -> [B, len, ...]: row b keeps entries offsets[b] .. offsets[b] + len - 1.
// An undefined x stays undefined.
torch::Tensor cut_sequences(const torch::Tensor& x, const torch::Tensor& offsets, int64_t len);

}  // namespace utopia::algos
