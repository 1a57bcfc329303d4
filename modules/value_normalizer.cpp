#include "modules/value_normalizer.h"

#include <torch/torch.h>

#include "utopia/distributed/group.h"

namespace utopia::modules {

ValueNormalizerImpl::ValueNormalizerImpl(ValueNormalizerOptions options) : options_(options) {
  running_mean_ = register_buffer("running_mean", torch::zeros({1}, torch::kFloat64));
  running_mean_sq_ = register_buffer("running_mean_sq", torch::zeros({1}, torch::kFloat64));
  debiasing_term_ = register_buffer("debiasing_term", torch::zeros({1}, torch::kFloat64));
}

void ValueNormalizerImpl::update(const torch::Tensor& targets, const torch::Tensor& mask,
                                 distributed::Group* group) {
  torch::NoGradGuard no_grad;
  auto x = targets.to(torch::kFloat64);
  auto m = mask.to(torch::kFloat64).expand_as(x);
  torch::Tensor count, batch_mean, batch_mean_sq;
  if (group == nullptr) {
    count = m.sum().clamp_min(1.0);
    batch_mean = (x * m).sum() / count;
    batch_mean_sq = (x * x * m).sum() / count;
  } else {
    std::vector<torch::Tensor> sums = {torch::stack({(x * m).sum(), (x * x * m).sum(), m.sum()})};
    group->allreduce_sum(sums);
    count = sums[0][2].clamp_min(1.0);
    batch_mean = sums[0][0] / count;
    batch_mean_sq = sums[0][1] / count;
  }
  const double b = options_.beta;
  running_mean_.mul_(b).add_(batch_mean * (1 - b));
  running_mean_sq_.mul_(b).add_(batch_mean_sq * (1 - b));
  debiasing_term_.mul_(b).add_(1 - b);
}

torch::Tensor ValueNormalizerImpl::normalize(const torch::Tensor& x) const {
  auto debias = debiasing_term_.clamp_min(options_.epsilon);
  auto mean = running_mean_ / debias;
  auto var = (running_mean_sq_ / debias - mean * mean).clamp_min(1e-2);
  return ((x.to(torch::kFloat64) - mean) / var.sqrt()).to(x.scalar_type());
}

torch::Tensor ValueNormalizerImpl::denormalize(const torch::Tensor& x) const {
  auto debias = debiasing_term_.clamp_min(options_.epsilon);
  auto mean = running_mean_ / debias;
  auto var = (running_mean_sq_ / debias - mean * mean).clamp_min(1e-2);
  return (x.to(torch::kFloat64) * var.sqrt() + mean).to(x.scalar_type());
}

double ValueNormalizerImpl::mean() const {
  return (running_mean_ / debiasing_term_.clamp_min(options_.epsilon)).item<double>();
}

double ValueNormalizerImpl::stddev() const {
  auto debias = debiasing_term_.clamp_min(options_.epsilon);
  auto mean = running_mean_ / debias;
  return (running_mean_sq_ / debias - mean * mean).clamp_min(1e-2).sqrt().item<double>();
}

void popart_rescale(torch::nn::Linear& layer, double old_mean, double old_std, double new_mean,
                    double new_std) {
  torch::NoGradGuard no_grad;
  layer->weight.mul_(old_std / new_std);
  layer->bias.mul_(old_std).add_(old_mean - new_mean).div_(new_std);
}

}  // namespace utopia::modules
