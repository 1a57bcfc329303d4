// The observation purifier of UTOPIA and its ablations (section 3 of the design):
// per-agent observations are normalised (running mean/std per feature, pooled per
// agent type), then
//   guided_diffusion: noised to step d* and denoised back with the guided reverse
//                     process (first-order shift mu + s Sigma g(mu), or the exact
//                     quadratic-purity posterior mu / (1 + 2 s w Sigma));
//   diffusion:        the same without guidance (scale 0);
//   vae_shared:       the reconstruction from the mean latent of a VAE shared by agents;
//   shared_encoder, identity: the normalised observation itself (Dreamer-MA's encoder
//                     lives in the world model).
// All calls are batched over rows x agents; sampling uses the caller's generator, so
// two passes with copies of one generator draw the same noise.
#pragma once

#include <cstdint>
#include <vector>

#include <ATen/core/Generator.h>
#include <torch/nn/module.h>
#include <torch/optim/adam.h>

#include "modules/diffusion_schedule.h"
#include "modules/guidance_model.h"
#include "modules/mlp.h"
#include "modules/unet_mlp_denoiser.h"
#include "utopia/algos/model_based/model_based_options.h"
#include "utopia/core/metrics.h"

namespace utopia::algos {

// Running per-feature mean and variance of observations, pooled over agents of a type.
class ObsNormalizerImpl : public torch::nn::Module {
 public:
  ObsNormalizerImpl(int64_t n_agents, int64_t obs_dim, std::vector<int64_t> agent_type);
  // obs [R, N, O] of real rows.
  void update(const torch::Tensor& obs);
  // [..., N, O] -> same shape, (o - mean) / max(std, 0.01).
  torch::Tensor normalize(const torch::Tensor& obs) const;

 private:
  torch::Tensor agent_type_, count_, sum_, sum_sq_;  // per type; buffers
};
TORCH_MODULE(ObsNormalizer);

struct PurifierShape {
  int64_t n_agents = 0, obs_dim = 0, n_actions = 0;
  int64_t global_context_dim = 0;   // the RSSM state h appended to the context (0: none)
  std::vector<int64_t> agent_type;  // per agent (pooling of statistics and split weights)
};

class Purifier {
 public:
  Purifier(const ModelBasedOptions& options, PurifierShape shape);

  bool uses_diffusion() const;
  double guidance_scale() const;
  ObsNormalizer& normalizer() { return normalizer_; }
  // [R, N, A] one-hot last actions, [R, H] model state -> [R, N, context_dim]
  torch::Tensor context(const torch::Tensor& prev_action_one_hot,
                        const torch::Tensor& global) const;
  // x0 [R, N, O] normalised -> purified [R, N, O] (no gradients).
  torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                       at::Generator& generator);
  // The same with an explicit starting noise step, guidance scale and step rule
  // (inspect-filter sweeps).
  torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                       at::Generator& generator, int64_t purify_from, double scale, bool exact);
  bool exact_guidance() const { return options_.guidance.step == "exact"; }
  // One step of the diffusion (or VAE) and guidance losses on rows x0 [R, N, O].
  MetricRow train_step(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::GuidanceBatch& guidance, at::Generator& generator);
  // [N, O, 3] split weights (w_x, w_y, w_z), detached.
  torch::Tensor split_weights() const;

  // Modules and optimisers by name, for checkpoints and digests.
  std::vector<std::pair<std::string, torch::nn::Module*>> modules();
  std::vector<std::pair<std::string, torch::optim::Optimizer*>> optimizers();

 private:
  ModelBasedOptions options_;
  PurifierShape shape_;
  modules::DiffusionSchedule schedule_;
  ObsNormalizer normalizer_{nullptr};
  modules::UNetMlpDenoiser denoiser_{nullptr};
  modules::GuidanceModel guidance_{nullptr};
  modules::Mlp vae_encoder_{nullptr}, vae_decoder_{nullptr};
  std::unique_ptr<torch::optim::Adam> denoiser_optimizer_, predictor_optimizer_, split_optimizer_;
};

}  // namespace utopia::algos
