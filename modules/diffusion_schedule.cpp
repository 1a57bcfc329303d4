#include "modules/diffusion_schedule.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include <torch/torch.h>

namespace utopia::modules {

DiffusionSchedule::DiffusionSchedule(int64_t steps, BetaSchedule schedule) : steps_(steps) {
  if (steps < 1) throw std::invalid_argument("diffusion needs at least one step");
  const size_t n = static_cast<size_t>(steps);
  beta_.assign(n + 1, 0.0);
  if (schedule == BetaSchedule::cosine) {
    auto f = [&](double t) {
      const double c = std::cos((t / static_cast<double>(steps) + 0.008) / 1.008 * M_PI / 2);
      return c * c;
    };
    for (size_t d = 1; d <= n; ++d)
      beta_[d] = std::min(1.0 - f(static_cast<double>(d)) / f(static_cast<double>(d - 1)), 0.999);
  } else {
    const double scale = 1000.0 / static_cast<double>(steps), lo = 1e-4 * scale, hi = 0.02 * scale;
    for (size_t d = 1; d <= n; ++d) {
      const double frac = n == 1 ? 0.0 : static_cast<double>(d - 1) / static_cast<double>(n - 1);
      beta_[d] = std::min(lo + (hi - lo) * frac, 0.999);
    }
  }
  alpha_bar_.assign(n + 1, 1.0);
  posterior_variance_.assign(n + 1, 0.0);
  for (size_t d = 1; d <= n; ++d) {
    alpha_bar_[d] = alpha_bar_[d - 1] * (1.0 - beta_[d]);
    posterior_variance_[d] = beta_[d] * (1.0 - alpha_bar_[d - 1]) / (1.0 - alpha_bar_[d]);
  }
  std::vector<float> a(n + 1), b(n + 1);
  for (size_t d = 0; d <= n; ++d) {
    a[d] = static_cast<float>(std::sqrt(alpha_bar_[d]));
    b[d] = static_cast<float>(std::sqrt(1.0 - alpha_bar_[d]));
  }
  sqrt_ab_ = torch::tensor(a);
  sqrt_one_minus_ab_ = torch::tensor(b);
}

torch::Tensor DiffusionSchedule::q_sample(const torch::Tensor& x0, const torch::Tensor& d,
                                          const torch::Tensor& eps) const {
  auto a = sqrt_ab_.index_select(0, d).unsqueeze(1);
  auto b = sqrt_one_minus_ab_.index_select(0, d).unsqueeze(1);
  return a * x0 + b * eps;
}

torch::Tensor DiffusionSchedule::ddpm_mean(const torch::Tensor& x_d, const torch::Tensor& eps,
                                           int64_t d) const {
  const double alpha = 1.0 - beta(d);
  return (x_d - (beta(d) / std::sqrt(1.0 - alpha_bar(d))) * eps) / std::sqrt(alpha);
}

torch::Tensor DiffusionSchedule::ddim_step(const torch::Tensor& x_d, const torch::Tensor& eps,
                                           int64_t d, int64_t to) const {
  const double ab = alpha_bar(d), ab_to = alpha_bar(to);
  auto x0 = (x_d - std::sqrt(1.0 - ab) * eps) / std::sqrt(ab);
  return std::sqrt(ab_to) * x0 + std::sqrt(1.0 - ab_to) * eps;
}

std::vector<int64_t> DiffusionSchedule::respaced(int64_t from, int64_t count) {
  count = std::max<int64_t>(1, std::min(count, from));
  std::vector<int64_t> out;
  for (int64_t k = 0; k <= count; ++k) {
    const int64_t d = static_cast<int64_t>(std::llround(
        static_cast<double>(from) * static_cast<double>(count - k) / static_cast<double>(count)));
    if (out.empty() || d < out.back()) out.push_back(d);
  }
  return out;
}

BetaSchedule parse_beta_schedule(const std::string& name) {
  if (name == "cosine") return BetaSchedule::cosine;
  if (name == "linear") return BetaSchedule::linear;
  throw std::invalid_argument("unknown beta schedule " + name);
}

}  // namespace utopia::modules
