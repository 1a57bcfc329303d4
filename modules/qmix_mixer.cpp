#include "modules/qmix_mixer.h"

#include <torch/torch.h>

namespace utopia::modules {

namespace nn = torch::nn;

QmixMixerImpl::QmixMixerImpl(QmixMixerOptions o) : options_(o) {
  hyper_w1_ = register_module(
      "hyper_w1", nn::Sequential(nn::Linear(o.state_dim, o.hypernet_hidden), nn::ReLU(),
                                 nn::Linear(o.hypernet_hidden, o.embed_dim * o.n_agents)));
  hyper_b1_ = register_module("hyper_b1", nn::Linear(o.state_dim, o.embed_dim));
  hyper_w2_ = register_module("hyper_w2",
                              nn::Sequential(nn::Linear(o.state_dim, o.hypernet_hidden), nn::ReLU(),
                                             nn::Linear(o.hypernet_hidden, o.embed_dim)));
  hyper_b2_ = register_module("hyper_b2", nn::Sequential(nn::Linear(o.state_dim, o.embed_dim),
                                                         nn::ReLU(), nn::Linear(o.embed_dim, 1)));
}

torch::Tensor QmixMixerImpl::forward(const torch::Tensor& agent_qs, const torch::Tensor& states) {
  auto lead = agent_qs.sizes().vec();
  lead.pop_back();
  auto qs = agent_qs.reshape({-1, 1, options_.n_agents});
  auto s = states.reshape({-1, options_.state_dim});
  auto w1 = torch::abs(hyper_w1_->forward(s)).view({-1, options_.n_agents, options_.embed_dim});
  auto b1 = hyper_b1_->forward(s).view({-1, 1, options_.embed_dim});
  auto hidden = torch::elu(torch::bmm(qs, w1) + b1);
  auto w2 = torch::abs(hyper_w2_->forward(s)).view({-1, options_.embed_dim, 1});
  auto v = hyper_b2_->forward(s).view({-1, 1, 1});
  auto q_tot = torch::bmm(hidden, w2) + v;
  lead.push_back(1);
  return q_tot.view(lead);
}

}  // namespace utopia::modules
