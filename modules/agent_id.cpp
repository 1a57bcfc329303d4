#include "modules/agent_id.h"

#include <torch/torch.h>

namespace utopia::modules {

torch::Tensor agent_id_one_hot(at::IntArrayRef leading, int64_t n_agents) {
  std::vector<int64_t> view(leading.size() + 2, 1), size(leading.begin(), leading.end());
  view[view.size() - 2] = view.back() = n_agents;
  size.push_back(n_agents);
  size.push_back(n_agents);
  return torch::eye(n_agents).view(view).expand(size);
}

torch::Tensor append_agent_id(const torch::Tensor& per_agent) {
  const int64_t n = per_agent.size(-2);
  return torch::cat(
      {per_agent, agent_id_one_hot(per_agent.sizes().slice(0, per_agent.dim() - 2), n)}, -1);
}

}  // namespace utopia::modules
