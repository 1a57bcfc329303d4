#include "utopia/algos/model_based/purifier.h"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "modules/agent_id.h"
#include "modules/guided_sampling.h"
#include "utopia/distributed/gradient_average.h"
#include "utopia/distributed/group.h"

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

void ObsNormalizerImpl::update(const torch::Tensor& obs, distributed::Group* group) {
  auto x = obs.to(torch::kFloat64);  // [R, N, O]
  std::vector<torch::Tensor> add = {
      torch::full({x.size(1), 1}, static_cast<double>(x.size(0)), torch::kFloat64), x.sum(0),
      x.pow(2).sum(0)};
  if (group) group->allreduce_sum(add);
  count_.index_add_(0, agent_type_, add[0]);
  sum_.index_add_(0, agent_type_, add[1]);
  sum_sq_.index_add_(0, agent_type_, add[2]);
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
    : options_(options), shape_(std::move(shape)) {
  normalizer_ = ObsNormalizer(shape_.n_agents, shape_.obs_dim, shape_.agent_type);
}

torch::Tensor Purifier::context(const torch::Tensor& prev_action_one_hot,
                                const torch::Tensor& global) const {
  const int64_t r = prev_action_one_hot.size(0), n = shape_.n_agents;
  std::vector<torch::Tensor> parts = {prev_action_one_hot, modules::agent_id_one_hot({r}, n)};
  if (shape_.global_context_dim > 0) parts.push_back(global.unsqueeze(1).expand({r, n, -1}));
  return torch::cat(parts, 2);
}

torch::Tensor Purifier::purify(const torch::Tensor& x0, const torch::Tensor& context,
                               const modules::BatchNoise& noise,
                               const PurifySettings& /*settings*/) {
  return purify(x0, context, noise);
}

PurifySettings Purifier::settings() const {
  PurifySettings s;
  s.purify_from = options_.diffusion.purify_from;
  s.scale = guidance_scale();
  s.exact = exact_guidance();
  s.purity_power = purity_power();
  return s;
}

MetricRow Purifier::train_step(const torch::Tensor& /*x0*/, const torch::Tensor& /*context*/,
                               const modules::GuidanceBatch& /*guidance*/,
                               const modules::BatchNoise& /*noise*/, int64_t /*update*/) {
  return {};
}

std::vector<std::pair<std::string, torch::nn::Module*>> Purifier::modules() {
  return {{"normalizer", normalizer_.get()}};
}

torch::Tensor IdentityPurifier::purify(const torch::Tensor& x0, const torch::Tensor& /*context*/,
                                       const modules::BatchNoise& /*noise*/) {
  return x0;
}

VaePurifier::VaePurifier(const ModelBasedOptions& options, PurifierShape shape)
    : Purifier(options, std::move(shape)) {
  const int64_t h = options.world_model.hidden, o = shape_.obs_dim, l = options.vae_latent;
  encoder_ = modules::Mlp(modules::MlpOptions(o, 2 * l).hidden(h));
  decoder_ = modules::Mlp(modules::MlpOptions(l, o).hidden(h));
  std::vector<torch::Tensor> p = encoder_->parameters();
  for (auto& q : decoder_->parameters()) p.push_back(q);
  optimizer_ = std::make_unique<torch::optim::Adam>(p, torch::optim::AdamOptions(options.vae_lr));
}

torch::Tensor VaePurifier::purify(const torch::Tensor& x0, const torch::Tensor& /*context*/,
                                  const modules::BatchNoise& /*noise*/) {
  torch::NoGradGuard no_grad;
  return decoder_->forward(encoder_->forward(x0).chunk(2, -1)[0]);
}

MetricRow VaePurifier::train_step(const torch::Tensor& x0, const torch::Tensor& /*context*/,
                                  const modules::GuidanceBatch& /*guidance*/,
                                  const modules::BatchNoise& noise, int64_t /*update*/) {
  auto rows = x0.reshape({x0.size(0) * x0.size(1), x0.size(2)});
  auto stats = encoder_->forward(rows).chunk(2, 1);
  auto log_var = stats[1].clamp(-10.0, 10.0);
  auto z =
      stats[0] + (0.5 * log_var).exp() * noise.per_row(x0.size(1)).randn(stats[0].sizes().vec());
  auto recon = (decoder_->forward(z) - rows).pow(2).sum(1).mean();
  auto kl = (0.5 * (stats[0].pow(2) + log_var.exp() - 1 - log_var)).sum(1).mean();
  auto loss = recon + options_.vae_beta * kl;
  optimizer_->zero_grad();
  loss.backward();
  const double samples = static_cast<double>(rows.size(0));
  distributed::average_gradients(
      group_, {{encoder_->parameters(), samples}, {decoder_->parameters(), samples}});
  optimizer_->step();
  return {{"diffusion/loss", loss.item<double>()}};
}

std::vector<std::pair<std::string, torch::nn::Module*>> VaePurifier::modules() {
  auto out = Purifier::modules();
  out.emplace_back("vae_encoder", encoder_.get());
  out.emplace_back("vae_decoder", decoder_.get());
  return out;
}

std::vector<std::pair<std::string, torch::optim::Optimizer*>> VaePurifier::optimizers() {
  return {{"vae_optimizer", optimizer_.get()}};
}

DiffusionPurifier::DiffusionPurifier(const ModelBasedOptions& options, PurifierShape shape)
    : Purifier(options, std::move(shape)),
      schedule_(options.diffusion.steps, options.diffusion.schedule) {
  modules::UNetMlpOptions u;
  u.data_dim = shape_.obs_dim;
  u.context_dim = shape_.n_actions + shape_.n_agents + shape_.global_context_dim;
  u.widths = options.diffusion.widths;
  denoiser_ = modules::UNetMlpDenoiser(u);
  denoiser_optimizer_ = std::make_unique<torch::optim::Adam>(
      denoiser_->parameters(), torch::optim::AdamOptions(options.diffusion.lr));
}

torch::Tensor DiffusionPurifier::noise_weight(int64_t rows, double /*power*/) const {
  return torch::zeros({rows * shape_.n_agents, shape_.obs_dim});
}

torch::Tensor DiffusionPurifier::purify(const torch::Tensor& x0, const torch::Tensor& context,
                                        const modules::BatchNoise& noise) {
  return purify(x0, context, noise, settings());
}

torch::Tensor DiffusionPurifier::purify(const torch::Tensor& x0, const torch::Tensor& context,
                                        const modules::BatchNoise& noise,
                                        const PurifySettings& settings) {
  torch::NoGradGuard no_grad;
  const int64_t r = x0.size(0), n = x0.size(1), o = x0.size(2);
  auto rows = x0.reshape({r * n, o});
  auto ctx = context.reshape({r * n, context.size(2)});
  auto nw = noise_weight(r, settings.purity_power);
  const modules::BatchNoise agent_rows = noise.per_row(n);
  auto eps = agent_rows.randn(rows.sizes().vec());
  auto start = torch::full({r * n}, settings.purify_from, torch::kInt64);
  auto x = schedule_.q_sample(rows, start, eps);
  modules::GuidedSamplingOptions g;
  g.scale = settings.scale;
  g.exact = settings.exact;
  g.ddim = options_.diffusion.sampler == DiffusionSampler::ddim;
  g.ddim_steps = options_.diffusion.ddim_steps;
  auto eps_fn = [&](const torch::Tensor& xd, int64_t d) {
    return denoiser_->forward(xd, torch::full({xd.size(0)}, d, torch::kInt64), ctx);
  };
  x = modules::guided_reverse(schedule_, eps_fn, x, settings.purify_from, nw, g, agent_rows);
  return x.view({r, n, o});
}

MetricRow DiffusionPurifier::train_step(const torch::Tensor& x0, const torch::Tensor& context,
                                        const modules::GuidanceBatch& /*guidance*/,
                                        const modules::BatchNoise& noise, int64_t /*update*/) {
  const int64_t r = x0.size(0), n = x0.size(1), o = x0.size(2);
  auto rows = x0.reshape({r * n, o});
  auto ctx = context.reshape({r * n, context.size(2)});
  const modules::BatchNoise agent_rows = noise.per_row(n);
  auto d = agent_rows.randint(1, schedule_.steps() + 1, {r * n});
  auto eps = agent_rows.randn(rows.sizes().vec());
  auto predicted = denoiser_->forward(schedule_.q_sample(rows, d, eps), d, ctx);
  auto loss = (predicted - eps).pow(2).sum(1).mean();
  denoiser_optimizer_->zero_grad();
  loss.backward();
  distributed::average_gradients(group_, denoiser_->parameters(), static_cast<double>(r * n));
  denoiser_optimizer_->step();
  return {{"diffusion/loss", loss.item<double>()}};
}

std::vector<std::pair<std::string, torch::nn::Module*>> DiffusionPurifier::modules() {
  auto out = Purifier::modules();
  out.emplace_back("denoiser", denoiser_.get());
  return out;
}

std::vector<std::pair<std::string, torch::optim::Optimizer*>> DiffusionPurifier::optimizers() {
  return {{"denoiser_optimizer", denoiser_optimizer_.get()}};
}

GuidedDiffusionPurifier::GuidedDiffusionPurifier(const ModelBasedOptions& options,
                                                 PurifierShape shape)
    : DiffusionPurifier(options, std::move(shape)) {
  modules::GuidanceModelOptions g;
  g.n_agents = shape_.n_agents;
  g.obs_dim = shape_.obs_dim;
  g.n_actions = shape_.n_actions;
  g.agent_type = shape_.agent_type;
  g.hidden = options.guidance.hidden;
  g.beta = options.guidance.beta;
  g.split_test = options.guidance.split_test;
  g.split_drop = options.guidance.split_drop;
  g.gate_temperature = options.guidance.gate_temperature;
  g.predictor_drop = options.guidance.predictor_drop;
  g.drop_floor = options.guidance.drop_floor;
  g.predictor_drop_fraction = options.guidance.predictor_drop_fraction;
  if (options.guidance.split_tying == SplitTying::entity) g.feature_tie = shape_.feature_entity;
  guidance_ = modules::GuidanceModel(g);
  predictor_optimizer_ = std::make_unique<torch::optim::Adam>(
      guidance_->predictor_parameters(), torch::optim::AdamOptions(options.guidance.lr));
  split_optimizer_ = std::make_unique<torch::optim::Adam>(
      guidance_->split_parameters(), torch::optim::AdamOptions(options.guidance.split_lr));
}

torch::Tensor GuidedDiffusionPurifier::noise_weight(int64_t rows, double power) const {
  auto nw = guidance_->noise_weight().detach();
  // p > 1 spares what the split is unsure of (w_x near 1/2) and still suppresses what it
  // has moved out of x; p = 1 (the paper's purity) leaves the weights untouched.
  if (power != 1.0) nw = nw.pow(power);
  return nw.repeat({rows, 1});
}

MetricRow GuidedDiffusionPurifier::train_step(const torch::Tensor& x0, const torch::Tensor& context,
                                              const modules::GuidanceBatch& guidance,
                                              const modules::BatchNoise& noise, int64_t update) {
  MetricRow m = DiffusionPurifier::train_step(x0, context, guidance, noise, update);
  auto losses = guidance_->losses(guidance);
  // Until the predictors have had split_warmup updates the split stays where it started:
  // trained against untrained R and V, whose outputs ignore every feature, the
  // bottleneck would push the task's features out of x before they could count.
  const bool train_split = update >= options_.guidance.split_warmup;
  // Both backward passes before either step: the split's graph holds the predictors'
  // weights, which a step would modify in place.
  split_optimizer_->zero_grad();
  if (train_split) losses.split.backward();
  predictor_optimizer_->zero_grad();  // the split loss must not train the predictors
  losses.predictors.backward();
  if (group_) {
    std::vector<distributed::GradientShare> shares;
    if (train_split) shares.push_back({guidance_->split_parameters(), losses.split_rows});
    shares.push_back({guidance_->predictor_parameters(), losses.predictor_rows});
    distributed::average_gradients(group_, shares);
  }
  if (train_split) split_optimizer_->step();
  predictor_optimizer_->step();
  m["guidance/transition_loss"] = losses.transition;
  m["guidance/reward_loss"] = losses.reward;
  m["guidance/value_loss"] = losses.value;
  m["guidance/split_loss"] = losses.split.item<double>();
  m["guidance/mean_w_x"] = guidance_->agent_weights().select(2, 0).mean().item<double>();
  return m;
}

std::vector<std::string> GuidedDiffusionPurifier::metric_names() const {
  return {"diffusion/loss",      "guidance/transition_loss", "guidance/reward_loss",
          "guidance/value_loss", "guidance/split_loss",      "guidance/mean_w_x"};
}

torch::Tensor GuidedDiffusionPurifier::split_weights() const {
  torch::NoGradGuard no_grad;
  return guidance_->agent_weights().detach().clone();
}

std::vector<std::pair<std::string, torch::nn::Module*>> GuidedDiffusionPurifier::modules() {
  auto out = DiffusionPurifier::modules();
  out.emplace_back("guidance", guidance_.get());
  return out;
}

std::vector<std::pair<std::string, torch::optim::Optimizer*>>
GuidedDiffusionPurifier::optimizers() {
  auto out = DiffusionPurifier::optimizers();
  out.emplace_back("predictor_optimizer", predictor_optimizer_.get());
  out.emplace_back("split_optimizer", split_optimizer_.get());
  return out;
}

std::unique_ptr<Purifier> make_purifier(const ModelBasedOptions& options, PurifierShape shape) {
  switch (options.purifier) {
    case PurifierKind::guided_diffusion:
      return std::make_unique<GuidedDiffusionPurifier>(options, std::move(shape));
    case PurifierKind::diffusion:
      return std::make_unique<DiffusionPurifier>(options, std::move(shape));
    case PurifierKind::vae_shared:
      return std::make_unique<VaePurifier>(options, std::move(shape));
    case PurifierKind::shared_encoder:
    case PurifierKind::identity:
      return std::make_unique<IdentityPurifier>(options, std::move(shape));
  }
  throw std::logic_error("make_purifier: unknown purifier kind");
}

}  // namespace utopia::algos
