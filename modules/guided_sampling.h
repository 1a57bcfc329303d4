// The reverse diffusion process with purity guidance (paper Eqs. 3, 11-13), for any
// epsilon predictor. With noise weights w = w_y + w_z per feature (normalised
// features, mean 0) the purity is log p(O=1|x) = -sum_f w_f x_f^2 and
//   DDPM, first order: mu' = mu + s Sigma grad log p(mu) = mu - 2 s Sigma w mu
//   DDPM, exact:       mu' = mu / (1 + 2 s w Sigma)  (the product of the Gaussian
//                      posterior and the quadratic purity; cannot overshoot)
//   DDIM, first order: eps' = eps - sqrt(1 - ab_d) s grad log p(x_d)  (score form)
//   DDIM, exact:       x_to / (1 + 2 s w Sigma_jump), Sigma_jump the variance of a
//                      DDPM jump from d to `to`.
// Sigma is the posterior variance beta~_d, 0 at d = 1 (last step unguided, as
// guided-diffusion's condition_mean with fixed small variances).
#pragma once

#include <cstdint>
#include <functional>

#include <torch/types.h>

#include "modules/batch_noise.h"
#include "modules/diffusion_schedule.h"

namespace utopia::modules {

struct GuidedSamplingOptions {
  double scale = 0.0;      // s; 0: no guidance
  bool exact = false;      // the exact quadratic-purity step instead of the first-order shift
  bool ddim = false;       // deterministic DDIM jumps instead of DDPM steps
  int64_t ddim_steps = 3;  // jumps from `from` to 0
};

// eps_theta(x_d, d) for a batch of rows at one step d.
using NoisePredictor = std::function<torch::Tensor(const torch::Tensor& x, int64_t d)>;

// From x at step `from` down to step 0. noise_weight broadcasts against x (0: a feature
// is kept as the denoiser has it); the batch's rows are x's. No gradients are taken.
torch::Tensor guided_reverse(const DiffusionSchedule& schedule, const NoisePredictor& eps,
                             torch::Tensor x, int64_t from, const torch::Tensor& noise_weight,
                             const GuidedSamplingOptions& options, const BatchNoise& noise);

}  // namespace utopia::modules
