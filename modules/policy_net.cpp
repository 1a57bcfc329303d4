#include "modules/policy_net.h"

#include <cmath>

#include <torch/torch.h>

namespace utopia::modules {

namespace {
void orthogonal(torch::nn::Linear& layer, double gain) {
  torch::NoGradGuard no_grad;
  torch::nn::init::orthogonal_(layer->weight, gain);
  torch::nn::init::zeros_(layer->bias);
}
}  // namespace

PolicyNetImpl::PolicyNetImpl(PolicyNetOptions o) : options_(o) {
  if (o.layer_norm_input())
    norm_ =
        register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.input_dim()})));
  fc1_ = register_module("fc1", torch::nn::Linear(o.input_dim(), o.hidden()));
  fc2_ = register_module("fc2", torch::nn::Linear(o.hidden(), o.hidden()));
  if (o.recurrent())
    gru_ = register_module(
        "gru", torch::nn::GRU(torch::nn::GRUOptions(o.hidden(), o.hidden()).batch_first(true)));
  head_ = register_module("head", torch::nn::Linear(o.hidden(), o.output_dim()));
  orthogonal(fc1_, std::sqrt(2.0));
  orthogonal(fc2_, std::sqrt(2.0));
  orthogonal(head_, o.output_gain());
}

torch::Tensor PolicyNetImpl::trunk(const torch::Tensor& inputs) {
  auto x = options_.layer_norm_input() ? norm_->forward(inputs) : inputs;
  return torch::relu(fc2_->forward(torch::relu(fc1_->forward(x))));
}

std::tuple<torch::Tensor, torch::Tensor> PolicyNetImpl::forward(const torch::Tensor& inputs,
                                                                const torch::Tensor& h0) {
  auto x = trunk(inputs);
  torch::Tensor h = h0;
  if (options_.recurrent()) std::tie(x, h) = gru_->forward(x, h0);
  return {head_->forward(x), h};
}

std::tuple<torch::Tensor, torch::Tensor> PolicyNetImpl::forward_with_states(
    const torch::Tensor& inputs, const torch::Tensor& h0) {
  TORCH_CHECK(options_.recurrent(), "forward_with_states needs a recurrent PolicyNet");
  // A one-layer GRU's output at step t is its state after step t.
  auto states = std::get<0>(gru_->forward(trunk(inputs), h0));
  return {head_->forward(states), states};
}

torch::Tensor PolicyNetImpl::initial_state(int64_t rows) const {
  return torch::zeros({1, rows, options_.hidden()});
}

}  // namespace utopia::modules
