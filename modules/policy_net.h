// The actor and critic networks of MAPPO/IPPO (the MAPPO code's R_Actor/R_Critic):
// optional input LayerNorm, a 2-layer ReLU MLP, an optional GRU, and a linear head;
// orthogonal initialisation (gain sqrt(2) in the trunk, `output_gain` on the head).
#pragma once

#include <cstdint>
#include <tuple>

#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>
#include <torch/nn/modules/rnn.h>

namespace utopia::modules {

struct PolicyNetOptions {
  int64_t input_dim = 0;
  int64_t output_dim = 0;  // n_actions for an actor, 1 for a critic
  int64_t hidden = 64;
  bool recurrent = true;         // GRU after the MLP (rmappo); false: MLP only (mappo)
  bool layer_norm_input = true;  // use_feature_normalization
  double output_gain = 0.01;     // 0.01 for the actor's logits, 1 for the critic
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
