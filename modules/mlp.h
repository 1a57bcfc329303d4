// A plain MLP: (Linear -> LayerNorm -> SiLU) x layers, then a linear output
// (DreamerV3's MLP block). The building block of the world-model heads.
#pragma once

#include <cstdint>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>

namespace utopia::modules {

struct MlpOptions {
  int64_t input_dim = 0;
  int64_t output_dim = 0;
  int64_t hidden = 128;
  int64_t layers = 2;             // hidden layers; 0 gives one linear map
  bool layer_norm = true;         // LayerNorm before each activation
  bool zero_init_output = false;  // DreamerV3's reward and critic heads start at 0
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
