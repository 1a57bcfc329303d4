#include "utopia/algos/ppo/ppo_loss.h"

#include <torch/torch.h>

#include "utopia/distributed/gradient_average.h"

namespace utopia::algos {

namespace {
// `count` is mask.sum(), taken once per mask (it is also the step's weight over ranks).
torch::Tensor masked_mean(const torch::Tensor& x, const torch::Tensor& mask,
                          const torch::Tensor& count) {
  return (x * mask).sum() / count.clamp_min(1.0);
}
}  // namespace

torch::Tensor huber(const torch::Tensor& error, double delta) {
  if (delta <= 0) return 0.5 * error.pow(2);
  auto a = error.abs();
  return torch::where(a <= delta, 0.5 * error.pow(2), delta * (a - 0.5 * delta));
}

PpoLosses ppo_losses(const PpoLossInput& in, const PpoLossOptions& o) {
  PpoLosses out;
  out.policy_count = in.policy_mask.sum();
  out.value_count = in.value_mask.sum();
  auto log_ratio = in.log_probs - in.old_log_probs;
  auto ratio = log_ratio.exp();
  auto surr1 = ratio * in.advantages;
  auto surr2 = ratio.clamp(1.0 - o.clip, 1.0 + o.clip) * in.advantages;
  out.policy = -masked_mean(torch::min(surr1, surr2), in.policy_mask, out.policy_count);
  out.entropy = masked_mean(in.entropy, in.policy_mask, out.policy_count);
  auto clipped = in.old_values + (in.values - in.old_values).clamp(-o.value_clip, o.value_clip);
  auto value_loss = torch::max(huber(in.returns - in.values, o.huber_delta),
                               huber(in.returns - clipped, o.huber_delta));
  out.value = masked_mean(value_loss, in.value_mask, out.value_count);
  {
    torch::NoGradGuard no_grad;
    out.approx_kl =
        masked_mean((ratio - 1) - log_ratio, in.policy_mask, out.policy_count).item<double>();
    out.clipfrac = masked_mean(((ratio - 1).abs() > o.clip).to(torch::kFloat32), in.policy_mask,
                               out.policy_count)
                       .item<double>();
  }
  return out;
}

void ppo_step(const PpoLosses& losses, torch::nn::Module& actor, torch::optim::Optimizer& actor_opt,
              torch::nn::Module& critic, torch::optim::Optimizer& critic_opt,
              const PpoStepOptions& o, MetricRow& sums) {
  // Both backward passes before either step (the networks share no parameters), so a
  // data-parallel step averages both gradients in one collective.
  actor_opt.zero_grad();
  (losses.policy - o.entropy_coef * losses.entropy).backward();
  critic_opt.zero_grad();
  (o.value_coef * losses.value).backward();
  if (o.group)
    distributed::average_gradients(o.group,
                                   {{actor.parameters(), losses.policy_count.item<double>()},
                                    {critic.parameters(), losses.value_count.item<double>()}});
  const double actor_norm = torch::nn::utils::clip_grad_norm_(actor.parameters(), o.grad_clip);
  actor_opt.step();
  const double critic_norm = torch::nn::utils::clip_grad_norm_(critic.parameters(), o.grad_clip);
  critic_opt.step();
  sums["losses/policy_loss"] += losses.policy.item<double>();
  sums["losses/value_loss"] += losses.value.item<double>();
  sums["losses/entropy"] += losses.entropy.item<double>();
  sums["losses/approx_kl"] += losses.approx_kl;
  sums["losses/clipfrac"] += losses.clipfrac;
  sums["losses/actor_grad_norm"] += actor_norm;
  sums["losses/critic_grad_norm"] += critic_norm;
}

}  // namespace utopia::algos
