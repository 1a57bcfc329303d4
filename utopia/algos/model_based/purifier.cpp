#include "utopia/algos/model_based/purifier.h"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "modules/guided_sampling.h"

namespace utopia::algos {

ObsNormalizerImpl::ObsNormalizerImpl(int64_t n_agents, int64_t obs_dim,
                                     std::vector<int64_t> agent_type) {
  if (agent_type.empty())
    for (int64_t i = 0; i < n_agents; ++i) agent_type.push_back(i);
  const int64_t types = *std::max_element(agent_type.begin(), agent_type.end()) + 1;
  agent_type_ = register_buffer("agent_type", torch::tensor(agent_type, torch::kInt64));
  count_ = register_buffer("count", torch::zeros({types, 1}, torch::kFloat64));
  sum_ = register_buffer("sum", torch::zeros({types, obs_dim}, torch::kFloat64));
  sum_sq_ = register_buffer("sum_sq", torch::zeros({types, obs_dim}, torch::kFloat64));
}

void ObsNormalizerImpl::update(const torch::Tensor& obs) {
  auto x = obs.to(torch::kFloat64);  // [R, N, O]
  count_.index_add_(0, agent_type_,
                    torch::full({x.size(1), 1}, static_cast<double>(x.size(0)), torch::kFloat64));
  sum_.index_add_(0, agent_type_, x.sum(0));
  sum_sq_.index_add_(0, agent_type_, x.pow(2).sum(0));
}

torch::Tensor ObsNormalizerImpl::normalize(const torch::Tensor& obs) const {
  auto n = count_.clamp_min(1.0);
  auto mean = sum_ / n;
  auto std = (sum_sq_ / n - mean.pow(2)).clamp_min(0.0).sqrt().clamp_min(0.01);
  auto m = mean.index_select(0, agent_type_).to(torch::kFloat32);
  auto s = std.index_select(0, agent_type_).to(torch::kFloat32);
  return (obs - m) / s;
}

Purifier::Purifier(const ModelBasedOptions& options, PurifierShape shape)
    : options_(options),
      shape_(shape),
      schedule_(options.diffusion.steps, modules::parse_beta_schedule(options.diffusion.schedule)) {
  normalizer_ = ObsNormalizer(shape.n_agents, shape.obs_dim, shape.agent_type);
  const int64_t context_dim = shape.n_actions + shape.n_agents + shape.global_context_dim;
  if (uses_diffusion()) {
    modules::UNetMlpOptions u;
    u.data_dim = shape.obs_dim;
    u.context_dim = context_dim;
    u.widths = options.diffusion.widths;
    denoiser_ = modules::UNetMlpDenoiser(u);
    denoiser_optimizer_ = std::make_unique<torch::optim::Adam>(
        denoiser_->parameters(), torch::optim::AdamOptions(options.diffusion.lr));
  }
  if (options.purifier == "guided_diffusion") {
    modules::GuidanceModelOptions g;
    g.n_agents = shape.n_agents;
    g.obs_dim = shape.obs_dim;
    g.n_actions = shape.n_actions;
    g.agent_type = shape.agent_type;
    g.hidden = options.guidance.hidden;
    g.beta = options.guidance.beta;
    guidance_ = modules::GuidanceModel(g);
    predictor_optimizer_ = std::make_unique<torch::optim::Adam>(
        guidance_->predictor_parameters(), torch::optim::AdamOptions(options.guidance.lr));
    split_optimizer_ = std::make_unique<torch::optim::Adam>(
        guidance_->split_parameters(), torch::optim::AdamOptions(options.guidance.split_lr));
  }
  if (options.purifier == "vae_shared") {
    const int64_t h = options.world_model.hidden, o = shape.obs_dim, l = options.vae_latent;
    vae_encoder_ = modules::Mlp(modules::MlpOptions{o, 2 * l, h, 2, true, false});
    vae_decoder_ = modules::Mlp(modules::MlpOptions{l, o, h, 2, true, false});
    std::vector<torch::Tensor> p = vae_encoder_->parameters();
    for (auto& q : vae_decoder_->parameters()) p.push_back(q);
    denoiser_optimizer_ =
        std::make_unique<torch::optim::Adam>(p, torch::optim::AdamOptions(options.diffusion.lr));
  }
}

bool Purifier::uses_diffusion() const {
  return options_.purifier == "guided_diffusion" || options_.purifier == "diffusion";
}

double Purifier::guidance_scale() const { return guidance_ ? options_.guidance.scale : 0.0; }

torch::Tensor Purifier::context(const torch::Tensor& prev_action_one_hot,
                                const torch::Tensor& global) const {
  const int64_t r = prev_action_one_hot.size(0), n = shape_.n_agents;
  std::vector<torch::Tensor> parts = {prev_action_one_hot,
                                      torch::eye(n).unsqueeze(0).expand({r, n, n})};
  if (shape_.global_context_dim > 0) parts.push_back(global.unsqueeze(1).expand({r, n, -1}));
  return torch::cat(parts, 2);
}

torch::Tensor Purifier::purify(const torch::Tensor& x0, const torch::Tensor& context,
                               at::Generator& generator) {
  return purify(x0, context, generator, options_.diffusion.purify_from, guidance_scale(),
                exact_guidance());
}

torch::Tensor Purifier::purify(const torch::Tensor& x0, const torch::Tensor& context,
                               at::Generator& generator, int64_t purify_from, double scale,
                               bool exact) {
  torch::NoGradGuard no_grad;
  if (options_.purifier == "vae_shared")
    return vae_decoder_->forward(vae_encoder_->forward(x0).chunk(2, -1)[0]);
  if (!uses_diffusion()) return x0;
  const int64_t r = x0.size(0), n = x0.size(1), o = x0.size(2);
  auto rows = x0.reshape({r * n, o});
  auto ctx = context.reshape({r * n, context.size(2)});
  auto nw =
      guidance_ ? guidance_->noise_weight().detach().repeat({r, 1}) : torch::zeros({r * n, o});
  auto eps = torch::randn(rows.sizes(), generator, rows.options());
  auto start = torch::full({r * n}, purify_from, torch::kInt64);
  auto x = schedule_.q_sample(rows, start, eps);
  modules::GuidedSamplingOptions g;
  g.scale = scale;
  g.exact = exact;
  g.ddim = options_.diffusion.sampler == "ddim";
  g.ddim_steps = options_.diffusion.ddim_steps;
  auto eps_fn = [&](const torch::Tensor& xd, int64_t d) {
    return denoiser_->forward(xd, torch::full({xd.size(0)}, d, torch::kInt64), ctx);
  };
  x = modules::guided_reverse(schedule_, eps_fn, x, purify_from, nw, g, generator);
  return x.view({r, n, o});
}

MetricRow Purifier::train_step(const torch::Tensor& x0, const torch::Tensor& context,
                               const modules::GuidanceBatch& guidance, at::Generator& gen) {
  MetricRow m;
  const int64_t r = x0.size(0), n = x0.size(1), o = x0.size(2);
  auto rows = x0.reshape({r * n, o});
  if (uses_diffusion()) {
    auto ctx = context.reshape({r * n, context.size(2)});
    auto d = torch::randint(1, schedule_.steps() + 1, {r * n}, gen, torch::kInt64);
    auto eps = torch::randn(rows.sizes(), gen, rows.options());
    auto predicted = denoiser_->forward(schedule_.q_sample(rows, d, eps), d, ctx);
    auto loss = (predicted - eps).pow(2).sum(1).mean();
    denoiser_optimizer_->zero_grad();
    loss.backward();
    denoiser_optimizer_->step();
    m["diffusion/loss"] = loss.item<double>();
  }
  if (vae_encoder_) {
    auto stats = vae_encoder_->forward(rows).chunk(2, 1);
    auto log_var = stats[1].clamp(-10.0, 10.0);
    auto z = stats[0] + (0.5 * log_var).exp() * torch::randn(stats[0].sizes(), gen, rows.options());
    auto recon = (vae_decoder_->forward(z) - rows).pow(2).sum(1).mean();
    auto kl = (0.5 * (stats[0].pow(2) + log_var.exp() - 1 - log_var)).sum(1).mean();
    auto loss = recon + options_.vae_beta * kl;
    denoiser_optimizer_->zero_grad();
    loss.backward();
    denoiser_optimizer_->step();
    m["diffusion/loss"] = loss.item<double>();
  }
  if (guidance_) {
    auto losses = guidance_->losses(guidance);
    // Both backward passes before either step: the split's graph holds the predictors'
    // weights, which a step would modify in place.
    split_optimizer_->zero_grad();
    losses.split.backward();
    predictor_optimizer_->zero_grad();  // the split loss must not train the predictors
    losses.predictors.backward();
    split_optimizer_->step();
    predictor_optimizer_->step();
    m["guidance/transition_loss"] = losses.transition;
    m["guidance/reward_loss"] = losses.reward;
    m["guidance/value_loss"] = losses.value;
    m["guidance/split_loss"] = losses.split.item<double>();
    m["guidance/mean_w_x"] = guidance_->agent_weights().select(2, 0).mean().item<double>();
  }
  return m;
}

torch::Tensor Purifier::split_weights() const {
  if (!guidance_) return torch::Tensor();
  torch::NoGradGuard no_grad;
  return guidance_->agent_weights().detach().clone();
}

std::vector<std::pair<std::string, torch::nn::Module*>> Purifier::modules() {
  std::vector<std::pair<std::string, torch::nn::Module*>> out = {{"normalizer", normalizer_.get()}};
  if (denoiser_) out.emplace_back("denoiser", denoiser_.get());
  if (guidance_) out.emplace_back("guidance", guidance_.get());
  if (vae_encoder_) {
    out.emplace_back("vae_encoder", vae_encoder_.get());
    out.emplace_back("vae_decoder", vae_decoder_.get());
  }
  return out;
}

std::vector<std::pair<std::string, torch::optim::Optimizer*>> Purifier::optimizers() {
  std::vector<std::pair<std::string, torch::optim::Optimizer*>> out;
  if (denoiser_optimizer_) out.emplace_back("denoiser_optimizer", denoiser_optimizer_.get());
  if (predictor_optimizer_) out.emplace_back("predictor_optimizer", predictor_optimizer_.get());
  if (split_optimizer_) out.emplace_back("split_optimizer", split_optimizer_.get());
  return out;
}

}  // namespace utopia::algos
