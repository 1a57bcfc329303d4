// The recurrent agent network of QMIX/VDN/IQL (PyMARL's RNNAgent): one set of
// parameters shared by all agents; Linear -> ReLU -> GRU -> Linear to Q-values.
// Sequences run through the GRU in one call, so training is batched over time too.
#pragma once

#include <cstdint>
#include <tuple>

#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/rnn.h>

namespace utopia::modules {

struct RecurrentAgentOptions {
  int64_t input_dim = 0;  // obs (+ agent id one-hot) (+ last action one-hot)
  int64_t n_actions = 0;
  int64_t hidden = 64;  // PyMARL rnn_hidden_dim
};

class RecurrentAgentImpl : public torch::nn::Module {
 public:
  explicit RecurrentAgentImpl(RecurrentAgentOptions options);
  // inputs [rows, T, input_dim], h0 [1, rows, hidden] -> (q [rows, T, n_actions], h [1, rows,
  // hidden])
  std::tuple<torch::Tensor, torch::Tensor> forward(const torch::Tensor& inputs,
                                                   const torch::Tensor& h0);
  torch::Tensor initial_state(int64_t rows) const;
  const RecurrentAgentOptions& options() const { return options_; }

 private:
  RecurrentAgentOptions options_;
  torch::nn::Linear fc1_{nullptr};
  torch::nn::GRU gru_{nullptr};
  torch::nn::Linear fc2_{nullptr};
};
TORCH_MODULE(RecurrentAgent);

}  // namespace utopia::modules
