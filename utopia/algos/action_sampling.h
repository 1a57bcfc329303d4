// Choosing actions from policy logits under availability masks, on the CPU side with
// the algorithm's own generator (so acting is deterministic under the seed and cheap:
// no tensor op per agent).
#pragma once

#include <cstdint>
#include <random>
#include <vector>

namespace utopia::algos {

// logits [rows, n_actions], avail [rows, n_actions] -> actions [rows]: the most likely
// available action (greedy) or a sample from the softmax over the available ones.
// `scratch` is reused between calls.
void choose_masked_actions(const float* logits, const uint8_t* avail, int64_t rows,
                           int64_t n_actions, bool sample, std::mt19937_64& rng,
                           std::vector<double>& scratch, std::vector<int64_t>& actions);

}  // namespace utopia::algos
