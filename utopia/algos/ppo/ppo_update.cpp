#include "utopia/algos/ppo/ppo_update.h"

#include <algorithm>

#include <torch/torch.h>

#include "utopia/algos/ppo/masks.h"
#include "utopia/distributed/group.h"

namespace utopia::algos {

namespace {
torch::Tensor pick(const torch::Tensor& x, const torch::Tensor& idx, int64_t dim = 0) {
  return x.defined() ? x.index_select(dim, idx) : torch::Tensor();
}

// The mini-batch's approx_kl over every rank's samples (one allreduce of the KL sum and
// the count), so all ranks stop together.
double shared_approx_kl(const PpoLosses& losses, distributed::Group* group) {
  if (!group) return losses.approx_kl;
  const double count = losses.policy_count.item<double>();
  std::vector<torch::Tensor> sums = {
      torch::tensor({losses.approx_kl * count, count}, torch::kFloat64)};
  group->allreduce_sum(sums);
  return sums[0][0].item<double>() / std::max(sums[0][1].item<double>(), 1.0);
}
}  // namespace

PpoLossOptions ppo_loss_options(const PpoOptions& o) {
  PpoLossOptions loss;
  loss.clip = o.clip;
  loss.value_clip = o.value_clip;
  loss.huber_delta = o.huber_delta;
  return loss;
}

void set_learning_rate(torch::optim::Optimizer& optimizer, double lr) {
  for (auto& group : optimizer.param_groups())
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
}

double learning_rate(torch::optim::Optimizer& optimizer) {
  return static_cast<torch::optim::AdamOptions&>(optimizer.param_groups().front().options()).lr();
}

PpoStepOptions ppo_step_options(const PpoOptions& o, int64_t env_steps) {
  PpoStepOptions step;
  step.entropy_coef = entropy_coef_at(o, env_steps);
  step.value_coef = o.value_coef;
  step.grad_clip = o.grad_clip;
  return step;
}

MetricRow ppo_update(const PpoData& d, modules::PolicyNet& actor,
                     torch::optim::Optimizer& actor_optimizer, modules::PolicyNet& critic,
                     torch::optim::Optimizer& critic_optimizer, const PpoUpdateOptions& o,
                     const MiniBatchPlan& mini_batches) {
  MetricRow sums;
  int64_t count = 0;
  bool reached_target = false;
  for (int64_t epoch = 0; epoch < o.epochs && !reached_target; ++epoch) {
    for (const torch::Tensor& idx : mini_batches(epoch)) {
      auto logits =
          std::get<0>(actor->forward(pick(d.actor_inputs, idx), pick(d.actor_h0, idx, 1)));
      auto log_probs_all = masked_log_softmax(logits, pick(d.unavailable, idx));
      PpoLossInput in;
      in.log_probs = log_probs_all.gather(-1, pick(d.actions, idx).unsqueeze(-1)).squeeze(-1);
      in.entropy = -(log_probs_all.exp() * log_probs_all).sum(-1);
      in.old_log_probs =
          d.old_log_probs.defined() ? pick(d.old_log_probs, idx) : in.log_probs.detach();
      in.advantages = pick(d.advantages, idx);
      in.policy_mask = pick(d.policy_mask, idx);
      in.values =
          std::get<0>(critic->forward(pick(d.critic_inputs, idx), pick(d.critic_h0, idx, 1)))
              .squeeze(-1);
      in.old_values = pick(d.old_values, idx);
      in.returns = pick(d.returns, idx);
      in.value_mask = pick(d.value_mask, idx);
      const PpoLosses losses = ppo_losses(in, o.loss);
      if (o.target_kl > 0 && shared_approx_kl(losses, o.step.group) > o.target_kl) {
        reached_target = true;
        break;
      }
      ppo_step(losses, *actor, actor_optimizer, *critic, critic_optimizer, o.step, sums);
      ++count;
    }
  }
  for (auto& [name, v] : sums) v /= static_cast<double>(count);
  if (o.target_kl > 0) sums["losses/gradient_steps"] = static_cast<double>(count);
  return sums;
}

}  // namespace utopia::algos
