#include "utopia/algos/model_based/world_model.h"

#include <algorithm>

#include <torch/torch.h>

#include "modules/agent_id.h"

namespace utopia::algos {

torch::Tensor one_hot_actions(const torch::Tensor& actions, int64_t n_actions) {
  return torch::one_hot(actions, n_actions).to(torch::kFloat32);
}

WorldModelImpl::WorldModelImpl(const WorldModelConfig& c, WorldModelShape s)
    : config_(c), shape_(s) {
  const int64_t n = s.n_agents, o = s.obs_dim, a = s.n_actions, h = c.hidden;
  int64_t embed_dim = c.embed;
  if (s.per_agent_encoder) {
    const int64_t per_agent = std::max<int64_t>(16, (c.embed + n - 1) / n);
    encoder_ =
        register_module("encoder", modules::Mlp(modules::MlpOptions(o, per_agent).hidden(h)));
    embed_dim = per_agent * n;
  } else {
    encoder_ =
        register_module("encoder", modules::Mlp(modules::MlpOptions(n * o, embed_dim).hidden(h)));
  }
  modules::RssmOptions r;
  r.embed_dim = embed_dim;
  r.action_dim = n * a;
  r.deter = c.deter;
  r.hidden = h;
  r.groups = c.groups;
  r.classes = c.classes;
  r.gaussian = c.gaussian;
  r.gaussian_dim = c.gaussian_dim;
  r.unimix = c.unimix;
  rssm = register_module("rssm", modules::Rssm(r));
  const int64_t f = rssm->feature_dim();
  decoder_ =
      register_module("decoder", modules::AgentHead(modules::AgentHeadOptions(f, n, o).hidden(h)));
  const bool two_hot = c.reward_head == RewardHead::two_hot;
  reward_ = register_module(
      "reward", modules::Mlp(modules::MlpOptions(f + n * a, two_hot ? two_hot_.bins() : 1)
                                 .hidden(h)
                                 .zero_init_output(true)));
  cont_ = register_module("cont", modules::Mlp(modules::MlpOptions(f, 1).hidden(h)));
  avail_ = register_module("avail",
                           modules::AgentHead(modules::AgentHeadOptions(f, n + a, a).hidden(h)));
}

torch::Tensor WorldModelImpl::embed(const torch::Tensor& s_hat) {
  if (shape_.per_agent_encoder) return encoder_->forward(s_hat).flatten(-2);
  return encoder_->forward(s_hat.flatten(-2));
}

torch::Tensor WorldModelImpl::features(const torch::Tensor& deter,
                                       const torch::Tensor& stoch) const {
  return torch::cat({deter, stoch}, -1);
}

torch::Tensor WorldModelImpl::agent_ids(const torch::Tensor& features) const {
  return modules::agent_id_one_hot(features.sizes().slice(0, features.dim() - 1), shape_.n_agents);
}

torch::Tensor WorldModelImpl::decode(const torch::Tensor& features) {
  return decoder_->forward(features, agent_ids(features));
}

torch::Tensor WorldModelImpl::reward_raw(const torch::Tensor& features,
                                         const torch::Tensor& joint_action) {
  return reward_->forward(torch::cat({features, joint_action}, -1));
}

torch::Tensor WorldModelImpl::reward(const torch::Tensor& features,
                                     const torch::Tensor& joint_action) {
  auto raw = reward_raw(features, joint_action);
  return config_.reward_head == RewardHead::two_hot ? two_hot_.decode(raw) : raw.squeeze(-1);
}

torch::Tensor WorldModelImpl::cont_logit(const torch::Tensor& features) {
  return cont_->forward(features).squeeze(-1);
}

torch::Tensor WorldModelImpl::avail_logits(const torch::Tensor& features,
                                           const torch::Tensor& prev_action) {
  return avail_->forward(features, torch::cat({agent_ids(features), prev_action}, -1));
}

namespace {
torch::Tensor masked_mean(const torch::Tensor& x, const torch::Tensor& mask) {
  return (x * mask).sum() / mask.sum().clamp_min(1.0);
}

// The joint action before each step: zeros at t = 0. [B, T, N, A] -> [B, T+1, N*A]
torch::Tensor previous_joint_action(const torch::Tensor& actions) {
  auto joint = actions.flatten(2);
  return torch::cat({torch::zeros_like(joint.slice(1, 0, 1)), joint}, 1);
}
}  // namespace

WorldModelPass WorldModelImpl::pass(const WorldModelBatch& b, const modules::BatchNoise& noise) {
  WorldModelPass out;
  const int64_t batch = b.s_hat.size(0);
  auto ones = torch::ones({batch, 1});
  out.valid = torch::cat({ones, b.filled}, 1);
  out.cont_target = torch::cat({ones, 1 - b.terminated}, 1);
  out.prev_action = previous_joint_action(b.actions);

  auto seq = rssm->observe(embed(b.s_hat), out.prev_action, noise);
  auto feat = features(seq.deter, seq.stoch);  // [B, T+1, F]
  const int64_t steps = b.actions.size(1);

  auto decoder_loss = masked_mean((decode(feat) - b.s_hat).pow(2).sum({2, 3}), out.valid);
  auto step_feat = feat.slice(1, 0, steps);
  auto joint = b.actions.flatten(2);
  auto raw = reward_raw(step_feat, joint);
  auto reward_loss = config_.reward_head == RewardHead::two_hot
                         ? masked_mean(two_hot_.loss(raw, b.reward), b.filled)
                         : masked_mean((raw.squeeze(-1) - b.reward).pow(2), b.filled);
  auto cont_loss = masked_mean(torch::binary_cross_entropy_with_logits(
                                   cont_logit(feat), out.cont_target, {}, {}, at::Reduction::None),
                               out.valid);
  auto prev_own = torch::cat({torch::zeros_like(b.actions.slice(1, 0, 1)), b.actions}, 1);
  auto avail_loss =
      masked_mean(torch::binary_cross_entropy_with_logits(avail_logits(feat, prev_own), b.avail, {},
                                                          {}, at::Reduction::None)
                      .sum({2, 3}),
                  out.valid);
  torch::Tensor kl;
  modules::KlOptions k{config_.kl_dynamics, config_.kl_representation, config_.free_bits};
  auto kl_loss =
      masked_mean(modules::kl_loss(seq.posterior, seq.prior, config_.gaussian, k, &kl), out.valid);
  out.loss = decoder_loss + reward_loss + cont_loss + avail_loss + kl_loss;
  out.metrics["world_model/decoder_loss"] = decoder_loss.item<double>();
  out.metrics["world_model/reward_loss"] = reward_loss.item<double>();
  out.metrics["world_model/cont_loss"] = cont_loss.item<double>();
  out.metrics["world_model/avail_loss"] = avail_loss.item<double>();
  out.metrics["world_model/kl"] = masked_mean(kl, out.valid).item<double>();
  out.sequence.deter = seq.deter.detach();
  out.sequence.stoch = seq.stoch.detach();
  return out;
}

double WorldModelImpl::one_step_error(const WorldModelBatch& b, const modules::BatchNoise& noise) {
  torch::NoGradGuard no_grad;
  const int64_t batch = b.s_hat.size(0);
  auto valid = torch::cat({torch::ones({batch, 1}), b.filled}, 1);
  auto seq = rssm->observe(embed(b.s_hat), previous_joint_action(b.actions), noise);
  auto prior_stoch = rssm->sample(rssm->prior(seq.deter), noise);
  auto predicted = decode(features(seq.deter, prior_stoch));
  auto mask = valid.slice(1, 1).unsqueeze(2).unsqueeze(3);
  auto target = b.s_hat.slice(1, 1);
  auto count = (mask.sum() * target.size(2) * target.size(3)).clamp_min(1.0);
  auto mean = (target * mask).sum(std::vector<int64_t>{0, 1}) / mask.sum().clamp_min(1.0);
  auto variance = (((target - mean) * mask).pow(2)).sum() / count;
  auto error = (((predicted.slice(1, 1) - target) * mask).pow(2)).sum() / count;
  return (error / variance.clamp_min(1e-6)).item<double>();
}

}  // namespace utopia::algos
