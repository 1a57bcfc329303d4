#include "modules/two_hot.h"

#include <torch/torch.h>

namespace utopia::modules {

torch::Tensor symlog(const torch::Tensor& x) { return torch::sign(x) * torch::log1p(x.abs()); }
torch::Tensor symexp(const torch::Tensor& x) { return torch::sign(x) * torch::expm1(x.abs()); }

TwoHot::TwoHot(int64_t bins, double low, double high)
    : bins_(bins), low_(low), high_(high), grid_(torch::linspace(low, high, bins)) {}

torch::Tensor TwoHot::encode(const torch::Tensor& y) const {
  const double step = (high_ - low_) / static_cast<double>(bins_ - 1);
  auto position = ((symlog(y) - low_) / step).clamp(0.0, static_cast<double>(bins_ - 1));
  auto below = position.floor().clamp_max(static_cast<double>(bins_ - 2)).to(torch::kInt64);
  auto upper_weight = (position - below.to(position.scalar_type())).unsqueeze(-1);
  std::vector<int64_t> shape = y.sizes().vec();
  shape.push_back(bins_);
  auto targets = torch::zeros(shape, y.options());
  targets.scatter_(-1, below.unsqueeze(-1), 1 - upper_weight);
  targets.scatter_add_(-1, below.unsqueeze(-1) + 1, upper_weight);
  return targets;
}

torch::Tensor TwoHot::decode(const torch::Tensor& logits) const {
  return symexp((torch::softmax(logits, -1) * grid_).sum(-1));
}

torch::Tensor TwoHot::loss(const torch::Tensor& logits, const torch::Tensor& y) const {
  return -(encode(y) * torch::log_softmax(logits, -1)).sum(-1);
}

}  // namespace utopia::modules
