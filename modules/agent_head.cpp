#include "modules/agent_head.h"

#include <algorithm>

#include <torch/torch.h>

namespace utopia::modules {

AgentHeadImpl::AgentHeadImpl(AgentHeadOptions o) {
  from_features_ = register_module("from_features", torch::nn::Linear(o.feature_dim(), o.hidden()));
  from_agent_ = register_module(
      "from_agent",
      torch::nn::Linear(torch::nn::LinearOptions(o.agent_dim(), o.hidden()).bias(false)));
  norm_ = register_module("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.hidden()})));
  rest_ = register_module("rest", Mlp(MlpOptions(o.hidden(), o.output_dim())
                                          .hidden(o.hidden())
                                          .layers(std::max<int64_t>(0, o.layers() - 1))));
}

torch::Tensor AgentHeadImpl::forward(const torch::Tensor& features,
                                     const torch::Tensor& agent_inputs) {
  auto h = from_features_->forward(features).unsqueeze(-2) + from_agent_->forward(agent_inputs);
  return rest_->forward(torch::silu(norm_->forward(h)));
}

}  // namespace utopia::modules
