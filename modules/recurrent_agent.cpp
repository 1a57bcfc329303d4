#include "modules/recurrent_agent.h"

#include <torch/torch.h>

namespace utopia::modules {

RecurrentAgentImpl::RecurrentAgentImpl(RecurrentAgentOptions options) : options_(options) {
  fc1_ = register_module("fc1", torch::nn::Linear(options_.input_dim, options_.hidden));
  gru_ = register_module(
      "gru",
      torch::nn::GRU(torch::nn::GRUOptions(options_.hidden, options_.hidden).batch_first(true)));
  fc2_ = register_module("fc2", torch::nn::Linear(options_.hidden, options_.n_actions));
}

std::tuple<torch::Tensor, torch::Tensor> RecurrentAgentImpl::forward(const torch::Tensor& inputs,
                                                                     const torch::Tensor& h0) {
  auto x = torch::relu(fc1_->forward(inputs));
  auto [out, h] = gru_->forward(x, h0);
  return {fc2_->forward(out), h};
}

torch::Tensor RecurrentAgentImpl::initial_state(int64_t rows) const {
  return torch::zeros({1, rows, options_.hidden});
}

}  // namespace utopia::modules
