// The observation purifier of UTOPIA and its ablations (section 3 of the design):
// per-agent observations are normalised (running mean/std per feature, pooled per
// agent type), then purified by one implementation per kind (PurifierKind):
// GuidedDiffusionPurifier, DiffusionPurifier, VaePurifier, IdentityPurifier (identity
// and shared_encoder, which differ only in the world model's encoder).
// All calls are batched over rows x agents; sampling uses the caller's generator, so
// two passes with copies of one generator draw the same noise.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>
#include <torch/optim/adam.h>
#include "modules/batch_noise.h"

#include "modules/diffusion_schedule.h"
#include "modules/guidance_model.h"
#include "modules/mlp.h"
#include "modules/unet_mlp_denoiser.h"
#include "utopia/algos/model_based/model_based_options.h"
#include "utopia/core/metrics.h"

namespace utopia::distributed {
class Group;
}

namespace utopia::algos {

// Running per-feature mean and variance of observations, pooled over agents of a type.
class ObsNormalizerImpl : public torch::nn::Module {
 public:
  ObsNormalizerImpl(int64_t n_agents, int64_t obs_dim, std::vector<int64_t> agent_type);
  // obs [R, N, O] of real rows; with a group, those of all its ranks.
  void update(const torch::Tensor& obs, distributed::Group* group = nullptr);
  // [..., N, O] -> same shape, (o - mean) / max(std, 0.01).
  torch::Tensor normalize(const torch::Tensor& obs) const;

 private:
  torch::Tensor agent_type_, count_, sum_, sum_sq_;  // per type; buffers
};
TORCH_MODULE(ObsNormalizer);

struct PurifierShape {
  int64_t n_agents = 0, obs_dim = 0, n_actions = 0;
  int64_t global_context_dim = 0;       // the RSSM state h appended to the context (0: none)
  std::vector<int64_t> agent_type;      // per agent (pooling of statistics and split weights)
  std::vector<int64_t> feature_entity;  // per feature (guidance.split_tying entity)
};

// How the reverse process runs: the noise step it starts from, the guidance scale and step
// rule, and the power p on the purity weights (w_y + w_z)^p.
struct PurifySettings {
  int64_t purify_from = 5;
  double scale = 0.0;
  bool exact = false;
  double purity_power = 1.0;
};

// The interface of every purifier kind; make_purifier() builds the one the options name.
class Purifier {
 public:
  Purifier(const ModelBasedOptions& options, PurifierShape shape);
  virtual ~Purifier() = default;

  ObsNormalizer& normalizer() { return normalizer_; }
  // [R, N, A] one-hot last actions, [R, H] model state -> [R, N, context_dim]
  torch::Tensor context(const torch::Tensor& prev_action_one_hot,
                        const torch::Tensor& global) const;
  // x0 [R, N, O] normalised -> purified [R, N, O] (no gradients).
  virtual torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                               const modules::BatchNoise& noise) = 0;
  // The same with explicit settings (inspect-filter sweeps); kinds without diffusion
  // ignore them.
  virtual torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                               const modules::BatchNoise& noise, const PurifySettings& settings);
  // The settings purify() runs with: the options' own.
  PurifySettings settings() const;
  virtual double guidance_scale() const { return 0.0; }
  virtual bool exact_guidance() const { return false; }
  virtual double purity_power() const { return 1.0; }
  // One step of the kind's own losses on rows x0 [R, N, O] (none for identity), in the
  // world-model update counted `update` from 0 (schedules count from it).
  virtual MetricRow train_step(const torch::Tensor& x0, const torch::Tensor& context,
                               const modules::GuidanceBatch& guidance,
                               const modules::BatchNoise& noise, int64_t update);
  // The names train_step() reports.
  virtual std::vector<std::string> metric_names() const { return {}; }
  // [N, O, 3] split weights (w_x, w_y, w_z), detached; undefined without guidance.
  virtual torch::Tensor split_weights() const { return torch::Tensor(); }
  // The guidance model that trains the split (null for kinds without one).
  virtual modules::GuidanceModelImpl* guidance_model() { return nullptr; }

  // Modules and optimisers by name, for checkpoints and digests.
  virtual std::vector<std::pair<std::string, torch::nn::Module*>> modules();
  virtual std::vector<std::pair<std::string, torch::optim::Optimizer*>> optimizers() { return {}; }
  // Data parallel: train_step() averages each gradient over the group's ranks.
  void join(distributed::Group& group) { group_ = &group; }

 protected:
  ModelBasedOptions options_;
  distributed::Group* group_ = nullptr;
  PurifierShape shape_;
  ObsNormalizer normalizer_{nullptr};
};

// identity and shared_encoder: the normalised observation itself (Dreamer-MA's encoder
// lives in the world model).
class IdentityPurifier final : public Purifier {
 public:
  using Purifier::Purifier;
  using Purifier::purify;
  torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::BatchNoise& noise) override;
};

// The reconstruction from the mean latent of a VAE shared by agents (Table 1's ablation).
class VaePurifier final : public Purifier {
 public:
  VaePurifier(const ModelBasedOptions& options, PurifierShape shape);
  using Purifier::purify;
  torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::BatchNoise& noise) override;
  MetricRow train_step(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::GuidanceBatch& guidance, const modules::BatchNoise& noise,
                       int64_t update) override;
  std::vector<std::string> metric_names() const override { return {"diffusion/loss"}; }
  std::vector<std::pair<std::string, torch::nn::Module*>> modules() override;
  std::vector<std::pair<std::string, torch::optim::Optimizer*>> optimizers() override;

 private:
  modules::Mlp encoder_{nullptr}, decoder_{nullptr};
  std::unique_ptr<torch::optim::Adam> optimizer_;
};

// Noised to step d* and denoised back by the reverse process, unguided (the
// no-guidance ablation; GuidedDiffusionPurifier adds the guidance).
class DiffusionPurifier : public Purifier {
 public:
  DiffusionPurifier(const ModelBasedOptions& options, PurifierShape shape);
  torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::BatchNoise& noise) override;
  torch::Tensor purify(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::BatchNoise& noise, const PurifySettings& settings) override;
  MetricRow train_step(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::GuidanceBatch& guidance, const modules::BatchNoise& noise,
                       int64_t update) override;
  std::vector<std::string> metric_names() const override { return {"diffusion/loss"}; }
  std::vector<std::pair<std::string, torch::nn::Module*>> modules() override;
  std::vector<std::pair<std::string, torch::optim::Optimizer*>> optimizers() override;

 protected:
  // Per-feature weights of the guidance's purity term for `rows` rows of N agents,
  // [rows * N, O], raised to `power` (zeros: unguided).
  virtual torch::Tensor noise_weight(int64_t rows, double power) const;

  modules::DiffusionSchedule schedule_;
  modules::UNetMlpDenoiser denoiser_{nullptr};
  std::unique_ptr<torch::optim::Adam> denoiser_optimizer_;
};

// UTOPIA's purifier: the guided reverse process (first-order shift mu + s Sigma g(mu), or
// the exact quadratic-purity posterior mu / (1 + 2 s w Sigma)), with the guidance model
// (transition, reward and value predictors and the learned split) trained beside it.
class GuidedDiffusionPurifier final : public DiffusionPurifier {
 public:
  GuidedDiffusionPurifier(const ModelBasedOptions& options, PurifierShape shape);
  double guidance_scale() const override { return options_.guidance.scale; }
  bool exact_guidance() const override { return options_.guidance.step == GuidanceStep::exact; }
  double purity_power() const override { return options_.guidance.purity_power; }
  MetricRow train_step(const torch::Tensor& x0, const torch::Tensor& context,
                       const modules::GuidanceBatch& guidance, const modules::BatchNoise& noise,
                       int64_t update) override;
  std::vector<std::string> metric_names() const override;
  torch::Tensor split_weights() const override;
  modules::GuidanceModelImpl* guidance_model() override { return guidance_.get(); }
  std::vector<std::pair<std::string, torch::nn::Module*>> modules() override;
  std::vector<std::pair<std::string, torch::optim::Optimizer*>> optimizers() override;

 private:
  torch::Tensor noise_weight(int64_t rows, double power) const override;

  modules::GuidanceModel guidance_{nullptr};
  std::unique_ptr<torch::optim::Adam> predictor_optimizer_, split_optimizer_;
};

std::unique_ptr<Purifier> make_purifier(const ModelBasedOptions& options, PurifierShape shape);

}  // namespace utopia::algos
