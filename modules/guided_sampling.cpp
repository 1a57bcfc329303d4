#include "modules/guided_sampling.h"

#include <cmath>

#include <torch/torch.h>

#include "modules/guidance_model.h"

namespace utopia::modules {

torch::Tensor guided_reverse(const DiffusionSchedule& schedule, const NoisePredictor& eps_fn,
                             torch::Tensor x, int64_t from, const torch::Tensor& nw,
                             const GuidedSamplingOptions& o, const BatchNoise& noise) {
  torch::NoGradGuard no_grad;
  const double s = o.scale;
  if (!o.ddim) {
    for (int64_t d = from; d >= 1; --d) {
      auto mean = schedule.ddpm_mean(x, eps_fn(x, d), d);
      const double var = schedule.posterior_variance(d);
      if (s > 0 && var > 0)
        mean = o.exact ? mean / (1.0 + 2.0 * s * var * nw)
                       : mean + s * var * purity_gradient(mean, nw);
      x = d > 1 ? mean + std::sqrt(var) * noise.randn(x.sizes().vec()) : mean;
    }
    return x;
  }
  const auto steps = DiffusionSchedule::respaced(from, o.ddim_steps);
  for (size_t k = 0; k + 1 < steps.size(); ++k) {
    const int64_t d = steps[k], to = steps[k + 1];
    auto eps = eps_fn(x, d);
    const double ab = schedule.alpha_bar(d), ab_to = schedule.alpha_bar(to);
    if (s > 0 && !o.exact) eps = eps - std::sqrt(1.0 - ab) * s * purity_gradient(x, nw);
    x = schedule.ddim_step(x, eps, d, to);
    if (s > 0 && o.exact) {
      const double var = (1.0 - ab_to) / (1.0 - ab) * (1.0 - ab / ab_to);
      x = x / (1.0 + 2.0 * s * var * nw);
    }
  }
  return x;
}

}  // namespace utopia::modules
