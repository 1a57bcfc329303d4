#include "modules/rssm.h"

#include <torch/torch.h>

namespace utopia::modules {

namespace {
LatentStats detached(const LatentStats& s) {
  return {s.a.detach(), s.b.defined() ? s.b.detach() : s.b};
}
}  // namespace

RssmImpl::RssmImpl(RssmOptions o) : options_(o) {
  const int64_t raw = o.gaussian ? 2 * o.gaussian_dim : o.groups * o.classes;
  input_ = register_module("input", torch::nn::Linear(stoch_dim() + o.action_dim, o.hidden));
  input_norm_ =
      register_module("input_norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({o.hidden})));
  gru_ = register_module("gru", torch::nn::GRUCell(o.hidden, o.deter));
  prior_ = register_module("prior", Mlp(MlpOptions(o.deter, raw).hidden(o.hidden).layers(1)));
  posterior_ = register_module(
      "posterior", Mlp(MlpOptions(o.deter + o.embed_dim, raw).hidden(o.hidden).layers(1)));
}

int64_t RssmImpl::stoch_dim() const {
  return options_.gaussian ? options_.gaussian_dim : options_.groups * options_.classes;
}

torch::Tensor RssmImpl::deter_step(const torch::Tensor& deter, const torch::Tensor& stoch,
                                   const torch::Tensor& action) {
  auto x = torch::silu(input_norm_->forward(input_->forward(torch::cat({stoch, action}, -1))));
  return gru_->forward(x, deter);
}

LatentStats latent_stats(const torch::Tensor& raw, const RssmOptions& o) {
  if (o.gaussian) {
    auto parts = raw.chunk(2, -1);
    return {parts[0], torch::softplus(parts[1]) + 0.1};
  }
  std::vector<int64_t> shape = raw.sizes().vec();
  shape.back() = o.groups;
  shape.push_back(o.classes);
  auto probs = torch::softmax(raw.view(shape), -1);
  if (o.unimix > 0) probs = (1 - o.unimix) * probs + o.unimix / static_cast<double>(o.classes);
  return {probs.log(), torch::Tensor()};
}

LatentStats RssmImpl::prior(const torch::Tensor& deter) {
  return latent_stats(prior_->forward(deter), options_);
}

LatentStats RssmImpl::posterior(const torch::Tensor& deter, const torch::Tensor& embed) {
  return latent_stats(posterior_->forward(torch::cat({deter, embed}, -1)), options_);
}

torch::Tensor RssmImpl::noise(std::vector<int64_t> shape, const BatchNoise& batch_noise,
                              int64_t row_dim) const {
  if (options_.gaussian) {
    shape.push_back(options_.gaussian_dim);
    return batch_noise.randn(shape, row_dim);
  }
  shape.push_back(options_.groups);
  shape.push_back(options_.classes);
  auto u = batch_noise.rand(shape, row_dim).clamp(1e-10, 1.0 - 1e-7);
  return -(-u.log()).log();  // Gumbel(0, 1)
}

torch::Tensor RssmImpl::sample_with_noise(const LatentStats& s, const torch::Tensor& noise) const {
  if (options_.gaussian) return s.a + s.b * noise;
  auto index = (s.a + noise).argmax(-1, /*keepdim=*/true);  // Gumbel-max
  auto probs = s.a.exp();
  auto one_hot = torch::zeros_like(probs).scatter_(-1, index, 1.0);
  return (one_hot + (probs - probs.detach())).flatten(-2);  // straight-through
}

torch::Tensor RssmImpl::mode(const LatentStats& s) const {
  if (options_.gaussian) return s.a.detach();
  auto index = s.a.argmax(-1, /*keepdim=*/true);
  return torch::zeros_like(s.a).scatter_(-1, index, 1.0).flatten(-2).detach();
}

torch::Tensor RssmImpl::sample(const LatentStats& s, const BatchNoise& batch_noise) const {
  std::vector<int64_t> shape = s.a.sizes().vec();
  shape.resize(shape.size() - (options_.gaussian ? 1 : 2));
  return sample_with_noise(s, noise(shape, batch_noise));
}

RssmSequence RssmImpl::observe(const torch::Tensor& embed, const torch::Tensor& prev_action,
                               const BatchNoise& batch_noise) {
  const int64_t b = embed.size(0), steps = embed.size(1);
  auto deter = torch::zeros({b, options_.deter}, embed.options());
  auto stoch = torch::zeros({b, stoch_dim()}, embed.options());
  // Only what feeds the next step stays in the scan; the prior is a function of the
  // deterministic states alone and runs once over the whole sequence afterwards.
  std::vector<torch::Tensor> deters, stochs, post_a, post_b;
  auto noise_all = noise({steps, b}, batch_noise, 1);  // one draw for the whole scan
  for (int64_t t = 0; t < steps; ++t) {
    deter = deter_step(deter, stoch, prev_action.select(1, t));
    auto q = posterior(deter, embed.select(1, t));
    stoch = sample_with_noise(q, noise_all[t]);
    deters.push_back(deter);
    stochs.push_back(stoch);
    post_a.push_back(q.a);
    if (options_.gaussian) post_b.push_back(q.b);
  }
  RssmSequence out;
  out.deter = torch::stack(deters, 1);
  out.stoch = torch::stack(stochs, 1);
  out.posterior.a = torch::stack(post_a, 1);
  if (options_.gaussian) out.posterior.b = torch::stack(post_b, 1);
  out.prior = prior(out.deter);
  return out;
}

torch::Tensor latent_kl(const LatentStats& p, const LatentStats& q, bool gaussian) {
  if (gaussian) {
    auto var_ratio = (p.b / q.b).pow(2);
    auto t = ((p.a - q.a) / q.b).pow(2);
    return (0.5 * (var_ratio + t - 1 - var_ratio.log())).sum(-1);
  }
  return (p.a.exp() * (p.a - q.a)).sum({-2, -1});
}

torch::Tensor kl_loss(const LatentStats& posterior, const LatentStats& prior, bool gaussian,
                      const KlOptions& o, torch::Tensor* kl) {
  auto dyn = latent_kl(detached(posterior), prior, gaussian);
  auto rep = latent_kl(posterior, detached(prior), gaussian);
  if (kl) *kl = dyn.detach();
  return o.dynamics_scale * dyn.clamp_min(o.free_bits) +
         o.representation_scale * rep.clamp_min(o.free_bits);
}

}  // namespace utopia::modules
