// The actor and critic networks of MAPPO/IPPO (the MAPPO code's R_Actor/R_Critic):
// optional input LayerNorm, a 2-layer ReLU MLP, an optional GRU, and a linear head;
// orthogonal initialisation (gain sqrt(2) in the trunk, `output_gain` on the head).
#pragma once

#include <cstdint>
#include <tuple>

#include <torch/arg.h>
#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/modules/rnn.h>

namespace utopia::modules {

// Chainable, as LibTorch's options: PolicyNetOptions(in, out).hidden(64).recurrent(false).
struct PolicyNetOptions {
  PolicyNetOptions(int64_t input_dim, int64_t output_dim)
      : input_dim_(input_dim), output_dim_(output_dim) {}
  TORCH_ARG(int64_t, input_dim);
  TORCH_ARG(int64_t, output_dim);  // n_actions for an actor, 1 for a critic
  TORCH_ARG(int64_t, hidden) = 64;
  TORCH_ARG(bool, recurrent) = true;         // GRU after the MLP (rmappo); false: MLP only
  TORCH_ARG(bool, layer_norm_input) = true;  // use_feature_normalization
  TORCH_ARG(double, output_gain) = 0.01;     // 0.01 for the actor's logits, 1 for the critic
};

class PolicyNetImpl : public torch::nn::Module {
 public:
  explicit PolicyNetImpl(PolicyNetOptions options);
  // inputs [rows, T, input_dim], h0 [1, rows, hidden] -> (out [rows, T, output_dim], h)
  std::tuple<torch::Tensor, torch::Tensor> forward(const torch::Tensor& inputs,
                                                   const torch::Tensor& h0);
  // As forward(), but the second output is the GRU's state after every step
  // [rows, T, hidden] (recurrent nets only): where training chunks start.
  std::tuple<torch::Tensor, torch::Tensor> forward_with_states(const torch::Tensor& inputs,
                                                               const torch::Tensor& h0);
  torch::Tensor initial_state(int64_t rows) const;
  const PolicyNetOptions& options() const { return options_; }
  torch::nn::Linear& head() { return head_; }  // PopArt rescales it

 private:
  torch::Tensor trunk(const torch::Tensor& inputs);

  PolicyNetOptions options_;
  torch::nn::LayerNorm norm_{nullptr};
  torch::nn::Linear fc1_{nullptr}, fc2_{nullptr}, head_{nullptr};
  torch::nn::GRU gru_{nullptr};
};
TORCH_MODULE(PolicyNet);

}  // namespace utopia::modules
