// QMIX's monotonic mixing network (PyMARL's QMixer): hypernetworks on the global
// state produce non-negative weights (absolute values), so dQ_tot/dQ_i >= 0.
#pragma once

#include <cstdint>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/linear.h>

namespace utopia::modules {

struct QmixMixerOptions {
  int64_t n_agents = 0;
  int64_t state_dim = 0;
  int64_t embed_dim = 32;        // PyMARL mixing_embed_dim
  int64_t hypernet_hidden = 64;  // PyMARL hypernet_embed (2-layer hypernets)
};

class QmixMixerImpl : public torch::nn::Module {
 public:
  explicit QmixMixerImpl(QmixMixerOptions options);
  // agent_qs [..., n_agents], states [..., state_dim] -> q_tot [..., 1]
  torch::Tensor forward(const torch::Tensor& agent_qs, const torch::Tensor& states);

 private:
  QmixMixerOptions options_;
  torch::nn::Sequential hyper_w1_{nullptr}, hyper_w2_{nullptr}, hyper_b2_{nullptr};
  torch::nn::Linear hyper_b1_{nullptr};
};
TORCH_MODULE(QmixMixer);

}  // namespace utopia::modules
