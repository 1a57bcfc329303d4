#include "modules/mlp.h"

#include <torch/torch.h>

namespace utopia::modules {

MlpImpl::MlpImpl(MlpOptions o) : options_(o) {
  trunk_ = register_module("trunk", torch::nn::Sequential());
  int64_t width = o.input_dim();
  for (int64_t l = 0; l < o.layers(); ++l) {
    trunk_->push_back(torch::nn::Linear(width, o.hidden()));
    if (o.layer_norm())
      trunk_->push_back(torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.hidden()})));
    trunk_->push_back(torch::nn::SiLU());
    width = o.hidden();
  }
  out_ = register_module("out", torch::nn::Linear(width, o.output_dim()));
  if (o.zero_init_output()) {
    torch::NoGradGuard no_grad;
    out_->weight.zero_();
    out_->bias.zero_();
  }
}

torch::Tensor MlpImpl::forward(const torch::Tensor& x) {
  return out_->forward(trunk_->is_empty() ? x : trunk_->forward(x));
}

}  // namespace utopia::modules
