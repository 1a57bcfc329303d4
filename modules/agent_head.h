// A per-agent head on shared features: MLP([features, agent_input_i]) for every agent i,
// where the first layer's product with the shared features is computed once per row
// and broadcast over agents (W [f; a_i] = W_f f + W_a a_i). The same function as an MLP
// on the concatenation, at 1/N of the first layer's cost; with 32 x 32 latents that
// layer dominates the world model's decoder and availability heads.
#pragma once

#include <cstdint>

#include <torch/arg.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>

#include "modules/mlp.h"

namespace utopia::modules {

// Chainable, as LibTorch's options: AgentHeadOptions(f, a, out).hidden(64).
struct AgentHeadOptions {
  AgentHeadOptions(int64_t feature_dim, int64_t agent_dim, int64_t output_dim)
      : feature_dim_(feature_dim), agent_dim_(agent_dim), output_dim_(output_dim) {}
  TORCH_ARG(int64_t, feature_dim);  // shared per row
  TORCH_ARG(int64_t, agent_dim);    // per agent (id one-hot, own last action, ...)
  TORCH_ARG(int64_t, output_dim);
  TORCH_ARG(int64_t, hidden) = 128;
  TORCH_ARG(int64_t, layers) = 2;  // hidden layers, the first of them split as above (>= 1)
};

class AgentHeadImpl : public torch::nn::Module {
 public:
  explicit AgentHeadImpl(AgentHeadOptions options);
  // features [..., F], agent_inputs [..., N, A] -> [..., N, output_dim]
  torch::Tensor forward(const torch::Tensor& features, const torch::Tensor& agent_inputs);

 private:
  torch::nn::Linear from_features_{nullptr}, from_agent_{nullptr};
  torch::nn::LayerNorm norm_{nullptr};
  Mlp rest_{nullptr};
};
TORCH_MODULE(AgentHead);

}  // namespace utopia::modules
