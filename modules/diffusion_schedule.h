// The diffusion noise schedule and the reverse steps built on it (DDPM, Ho et al.
// 2020; DDIM, Song et al. 2021; classifier guidance as guided-diffusion's
// condition_mean). Index convention: d = 1..D noising steps, alpha_bar(0) = 1.
//
// Schedules (guided-diffusion's get_named_beta_schedule):
//   cosine: alpha_bar(d) = f(d) / f(0), f(t) = cos^2(((t/D + 0.008) / 1.008) pi/2),
//           beta_d = min(1 - alpha_bar(d) / alpha_bar(d-1), 0.999);
//   linear: beta_d from 1e-4 * 1000/D to 0.02 * 1000/D (the DDPM range rescaled to D
//           steps so that few steps still reach noise), capped at 0.999.
// Reverse variance: the posterior variance beta~_d = beta_d (1 - ab_{d-1}) / (1 - ab_d)
// ("fixedsmall"), which is 0 at d = 1: the last step is deterministic and unguided.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <torch/types.h>

namespace utopia::modules {

enum class BetaSchedule { cosine, linear };

class DiffusionSchedule {
 public:
  DiffusionSchedule(int64_t steps, BetaSchedule schedule);

  int64_t steps() const { return steps_; }
  // d in 0..D (0 gives 1 / 0 where it applies).
  double alpha_bar(int64_t d) const { return alpha_bar_[static_cast<size_t>(d)]; }
  double beta(int64_t d) const { return beta_[static_cast<size_t>(d)]; }
  double posterior_variance(int64_t d) const { return posterior_variance_[static_cast<size_t>(d)]; }

  // sqrt(ab_d) x0 + sqrt(1 - ab_d) eps, with d a per-row int64 tensor [rows] (1..D).
  torch::Tensor q_sample(const torch::Tensor& x0, const torch::Tensor& d,
                         const torch::Tensor& eps) const;
  // Mean of p(x_{d-1} | x_d) given the predicted noise: (x_d - beta_d / sqrt(1-ab_d) eps) /
  // sqrt(alpha_d).
  torch::Tensor ddpm_mean(const torch::Tensor& x_d, const torch::Tensor& eps, int64_t d) const;
  // Deterministic DDIM (eta = 0) from step d to step `to` < d.
  torch::Tensor ddim_step(const torch::Tensor& x_d, const torch::Tensor& eps, int64_t d,
                          int64_t to) const;
  // Evenly spaced steps from `from` down to 0 inclusive, `count` jumps (DDIM respacing).
  static std::vector<int64_t> respaced(int64_t from, int64_t count);

 private:
  int64_t steps_;
  std::vector<double> beta_, alpha_bar_, posterior_variance_;  // index 0..D
  torch::Tensor sqrt_ab_, sqrt_one_minus_ab_;                  // [D+1] float, for q_sample
};

BetaSchedule parse_beta_schedule(const std::string& name);

}  // namespace utopia::modules
