// A plain MLP: (Linear -> LayerNorm -> SiLU) x layers, then a linear output
// (DreamerV3's MLP block). The building block of the world-model heads.
#pragma once

#include <cstdint>

#include <torch/arg.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>

namespace utopia::modules {

// Chainable, as LibTorch's options: MlpOptions(in, out).hidden(64).layers(1).
struct MlpOptions {
  MlpOptions(int64_t input_dim, int64_t output_dim)
      : input_dim_(input_dim), output_dim_(output_dim) {}
  TORCH_ARG(int64_t, input_dim);
  TORCH_ARG(int64_t, output_dim);
  TORCH_ARG(int64_t, hidden) = 128;
  TORCH_ARG(int64_t, layers) = 2;             // hidden layers; 0 gives one linear map
  TORCH_ARG(bool, layer_norm) = true;         // LayerNorm before each activation
  TORCH_ARG(bool, zero_init_output) = false;  // DreamerV3's reward and critic heads start at 0
};

class MlpImpl : public torch::nn::Module {
 public:
  explicit MlpImpl(MlpOptions options);
  torch::Tensor forward(const torch::Tensor& x);
  const MlpOptions& options() const { return options_; }

 private:
  MlpOptions options_;
  torch::nn::Sequential trunk_{nullptr};
  torch::nn::Linear out_{nullptr};
};
TORCH_MODULE(Mlp);

}  // namespace utopia::modules
