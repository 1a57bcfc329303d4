#include "utopia/algos/model_based/imagination.h"

#include <torch/torch.h>

#include "modules/agent_id.h"
#include "utopia/algos/ppo/masks.h"

namespace utopia::algos {

torch::Tensor truncated_returns(const torch::Tensor& reward, double gamma, int64_t horizon) {
  // Every window of `horizon` rewards (zero-padded past the end) against gamma^k: one
  // matrix-vector product, not a loop over k.
  auto padded = torch::cat({reward, torch::zeros({reward.size(0), horizon}, reward.options())}, 1);
  auto discounts = torch::pow(gamma, torch::arange(horizon, torch::kFloat64)).to(reward.dtype());
  return padded.unfold(1, horizon, 1).matmul(discounts);  // [B, L+1]
}

ImaginedBatch imagine(WorldModel& wm, modules::PolicyNet& actor, const ImaginationStart& start,
                      const ImaginationOptions& o, const modules::BatchNoise& noise) {
  torch::NoGradGuard no_grad;
  const int64_t s = start.deter.size(0), a = wm->shape().n_actions;
  auto deter = start.deter, stoch = start.stoch, prev = start.prev_action;
  auto alive = torch::ones({s});
  std::vector<torch::Tensor> feats, inputs, blocked, acts, logps, rewards, terms, alives;
  for (int64_t k = 0; k < o.horizon; ++k) {
    auto feat = wm->features(deter, stoch);
    auto decoded = wm->decode(feat);
    auto in = modules::append_agent_id(o.last_action ? torch::cat({decoded, prev}, -1) : decoded);
    auto available = torch::sigmoid(wm->avail_logits(feat, prev)) > o.avail_threshold;
    auto none = available.any(-1, /*keepdim=*/true).logical_not();
    auto unavailable = available.logical_or(none).logical_not();  // none predicted: all allowed
    auto log_probs =
        masked_log_softmax(std::get<0>(actor->forward(in, torch::Tensor())), unavailable);
    auto u = noise.rand(log_probs.sizes().vec()).clamp(1e-10, 1.0 - 1e-7);
    auto action = (log_probs - (-u.log()).log()).argmax(-1);  // Gumbel-max
    auto one_hot = one_hot_actions(action, a);
    auto joint = one_hot.flatten(1);
    auto reward = wm->reward(feat, joint);
    deter = wm->rssm->deter_step(deter, stoch, joint);
    stoch = wm->rssm->sample(wm->rssm->prior(deter), noise);
    auto next_feat = wm->features(deter, stoch);
    auto terminal = (torch::sigmoid(wm->cont_logit(next_feat)) < 0.5).to(torch::kFloat32);
    feats.push_back(feat);
    inputs.push_back(in);
    blocked.push_back(unavailable);
    acts.push_back(action);
    logps.push_back(log_probs.gather(-1, action.unsqueeze(-1)).squeeze(-1));
    rewards.push_back(reward);
    terms.push_back(terminal);
    alives.push_back(alive);
    alive = alive * (1 - terminal);
    prev = one_hot;
  }
  feats.push_back(wm->features(deter, stoch));
  ImaginedBatch out;
  out.features = torch::stack(feats, 1);
  out.actor_inputs = torch::stack(inputs, 1);
  out.unavailable = torch::stack(blocked, 1);
  out.actions = torch::stack(acts, 1);
  out.log_probs = torch::stack(logps, 1);
  out.reward = torch::stack(rewards, 1);
  out.terminated = torch::stack(terms, 1);
  out.alive = torch::stack(alives, 1);
  return out;
}

}  // namespace utopia::algos
