#include "utopia/algos/ppo/return_scale.h"

#include <algorithm>

#include "utopia/distributed/group.h"

namespace utopia::algos {

double masked_percentile_range(const torch::Tensor& x, const torch::Tensor& mask, double low,
                               double high, distributed::Group* group) {
  auto values = x.masked_select(mask.to(torch::kBool)).to(torch::kFloat64);
  double range = 0;
  if (values.numel() > 0) {
    auto q = torch::quantile(values, torch::tensor({low, high}, torch::kFloat64));  // one sort
    range = (q[1] - q[0]).item<double>();
  }
  if (group == nullptr) return range;
  return group->sum(range) / group->size();
}

void ReturnScale::update(const torch::Tensor& returns, const torch::Tensor& mask,
                         distributed::Group* group) {
  const double range = masked_percentile_range(returns, mask, options_.low, options_.high, group);
  range_ = range_ < 0 ? range : options_.decay * range_ + (1 - options_.decay) * range;
}

double ReturnScale::divisor() const { return std::max(1.0, range_); }

}  // namespace utopia::algos
