// The epsilon predictor of the observation diffusion: a UNet over a flat vector.
// A sinusoidal embedding of the diffusion step d goes through a small MLP; with the
// context vector it conditions every residual block by FiLM (scale, shift). The down
// path narrows (widths[0] -> widths[1] -> ...), a middle block keeps the narrowest
// width, and the up path widens again, each up block taking the matching down block's
// output as a skip connection. Output: predicted noise, one value per feature.
#pragma once

#include <cstdint>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/linear.h>

namespace utopia::modules {

struct UNetMlpOptions {
  int64_t data_dim = 0;     // the observation vector's size
  int64_t context_dim = 0;  // [last action, agent id, model state], may be 0
  std::vector<int64_t> widths = {
      128, 64};                 // down path; CPU-sized (the design's 256 -> 128 -> 64 fits too)
  int64_t time_embedding = 32;  // sinusoidal features of d
  int64_t condition_dim = 64;   // the FiLM conditioning vector
};

// One residual block: LN -> SiLU -> Linear, FiLM, LN -> SiLU -> Linear, plus skip.
class FilmResBlockImpl : public torch::nn::Module {
 public:
  FilmResBlockImpl(int64_t in, int64_t out, int64_t condition_dim);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& condition);

 private:
  torch::nn::LayerNorm norm1_{nullptr}, norm2_{nullptr};
  torch::nn::Linear fc1_{nullptr}, fc2_{nullptr}, film_{nullptr}, skip_{nullptr};
};
TORCH_MODULE(FilmResBlock);

class UNetMlpDenoiserImpl : public torch::nn::Module {
 public:
  explicit UNetMlpDenoiserImpl(UNetMlpOptions options);
  // x [rows, data_dim], d [rows] int64 (1..D), context [rows, context_dim] -> eps [rows, data_dim]
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& d,
                        const torch::Tensor& context);
  const UNetMlpOptions& options() const { return options_; }

 private:
  UNetMlpOptions options_;
  torch::Tensor frequencies_;
  torch::nn::Linear time1_{nullptr}, time2_{nullptr}, in_{nullptr}, out_{nullptr};
  std::vector<FilmResBlock> down_, up_;
  FilmResBlock middle_{nullptr};
};
TORCH_MODULE(UNetMlpDenoiser);

// Sinusoidal features of integer steps: [rows] -> [rows, dim] (sin half, cos half).
torch::Tensor sinusoidal_embedding(const torch::Tensor& steps, const torch::Tensor& frequencies);

}  // namespace utopia::modules
