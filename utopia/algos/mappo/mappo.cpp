#include "utopia/algos/mappo/mappo.h"

#include <algorithm>
#include <numeric>

#include <torch/torch.h>

#include "utopia/algos/action_sampling.h"
#include "utopia/algos/mappo/gae.h"
#include "utopia/algos/mappo/ppo_loss.h"
#include "utopia/algos/serialize.h"

namespace utopia::algos {

namespace {

constexpr double kMaskedLogit = -1e10;

torch::Tensor blob(const void* data, std::vector<int64_t> sizes, torch::Dtype dtype) {
  return torch::from_blob(const_cast<void*>(data), sizes, torch::TensorOptions().dtype(dtype));
}

// [B*N, T, X] -> [B, T, N, X]
torch::Tensor to_btn(const torch::Tensor& rows, int64_t batch, int64_t agents) {
  return rows.view({batch, agents, rows.size(1), rows.size(2)}).permute({0, 2, 1, 3});
}

}  // namespace

torch::Tensor active_agent_mask(const torch::Tensor& avail) {
  const int64_t last = avail.dim() - 1;
  auto dead = avail.select(last, 0).logical_and(avail.sum(last) == 1);
  return dead.logical_not().to(torch::kFloat32);
}

Mappo::Mappo(const envs::EnvSpec& spec, MappoOptions options, uint64_t seed)
    : options_(options),
      n_agents_(spec.n_agents),
      n_actions_(spec.n_actions),
      obs_dim_(spec.obs_dim),
      state_dim_(spec.state_dim),
      rng_(seed) {
  const int64_t id = options_.agent_id ? n_agents_ : 0;
  modules::PolicyNetOptions actor{
      obs_dim_ + id, n_actions_, options_.hidden, options_.recurrent, options_.layer_norm_input,
      0.01};
  modules::PolicyNetOptions critic{(options_.centralised_critic ? state_dim_ : obs_dim_) + id,
                                   1,
                                   options_.hidden,
                                   options_.recurrent,
                                   options_.layer_norm_input,
                                   1.0};
  actor_ = modules::PolicyNet(actor);
  critic_ = modules::PolicyNet(critic);
  value_norm_ = modules::ValueNormalizer();
  actor_optimizer_ = std::make_unique<torch::optim::Adam>(
      actor_->parameters(), torch::optim::AdamOptions(options_.lr).eps(options_.optim_eps));
  critic_optimizer_ = std::make_unique<torch::optim::Adam>(
      critic_->parameters(), torch::optim::AdamOptions(options_.critic_lr).eps(options_.optim_eps));
}

void Mappo::begin_episodes(int num_envs) { hidden_ = actor_->initial_state(num_envs * n_agents_); }

void Mappo::act(const float* obs, const uint8_t* avail, int num_envs, int64_t /*env_steps*/,
                bool explore, std::vector<int64_t>& actions) {
  const int64_t rows = num_envs * n_agents_, id = options_.agent_id ? n_agents_ : 0,
                in = obs_dim_ + id;
  act_inputs_.assign(static_cast<size_t>(rows * in), 0.0f);
  for (int64_t r = 0; r < rows; ++r) {
    float* row = act_inputs_.data() + r * in;
    std::copy(obs + r * obs_dim_, obs + (r + 1) * obs_dim_, row);
    if (id) row[obs_dim_ + r % n_agents_] = 1.0f;
  }
  torch::Tensor logits;
  {
    torch::NoGradGuard no_grad;
    std::tie(logits, hidden_) =
        actor_->forward(blob(act_inputs_.data(), {rows, 1, in}, torch::kFloat32), hidden_);
    logits = logits.view({rows, n_actions_}).contiguous();
  }
  choose_masked_actions(logits.data_ptr<float>(), avail, rows, n_actions_, explore, rng_, probs_,
                        actions);
}

torch::Tensor Mappo::with_agent_id(const torch::Tensor& per_agent) const {
  const int64_t b = per_agent.size(0), t = per_agent.size(1);
  auto x = per_agent;
  if (options_.agent_id)
    x = torch::cat(
        {x, torch::eye(n_agents_).view({1, 1, n_agents_, n_agents_}).expand({b, t, -1, -1})}, 3);
  return x.permute({0, 2, 1, 3}).reshape({b * n_agents_, t, x.size(3)});
}

torch::Tensor Mappo::critic_inputs(const torch::Tensor& obs, const torch::Tensor& state) const {
  if (!options_.centralised_critic) return with_agent_id(obs);
  return with_agent_id(state.unsqueeze(2).expand({-1, -1, n_agents_, -1}));
}

MetricRow Mappo::update(const data::EpisodeBatch& b) {
  const auto& s = b.shape;
  const int64_t e = b.n_episodes, limit = s.max_steps, n = n_agents_;
  const int64_t steps = *std::max_element(b.length.begin(), b.length.end());
  auto obs =
      blob(b.obs.data(), {e, limit + 1, n, obs_dim_}, torch::kFloat32).slice(1, 0, steps + 1);
  auto state =
      blob(b.state.data(), {e, limit + 1, state_dim_}, torch::kFloat32).slice(1, 0, steps + 1);
  auto avail = blob(b.avail.data(), {e, limit + 1, n, n_actions_}, torch::kUInt8)
                   .slice(1, 0, steps)
                   .to(torch::kBool);
  auto actions = blob(b.actions.data(), {e, limit, n}, torch::kInt64).slice(1, 0, steps);
  auto reward = blob(b.reward.data(), {e, limit}, torch::kFloat32).slice(1, 0, steps);
  auto terminated = blob(b.terminated.data(), {e, limit}, torch::kFloat32).slice(1, 0, steps);
  auto filled = blob(b.filled.data(), {e, limit}, torch::kFloat32).slice(1, 0, steps);
  auto mask = filled.unsqueeze(2) * active_agent_mask(avail);  // [E, T, N]
  auto unavailable = avail.logical_not();

  auto actor_in = with_agent_id(obs.slice(1, 0, steps));  // [E*N, T, in]
  auto critic_in = critic_inputs(obs, state);             // [E*N, T+1, in]
  auto policy = [&](const torch::Tensor& rows_in, int64_t episodes, const torch::Tensor& blocked) {
    auto logits = to_btn(
        std::get<0>(actor_->forward(rows_in, actor_->initial_state(rows_in.size(0)))), episodes, n);
    return torch::log_softmax(logits.masked_fill(blocked, kMaskedLogit), 3);
  };
  auto value = [&](const torch::Tensor& rows_in, int64_t episodes) {
    return to_btn(std::get<0>(critic_->forward(rows_in, critic_->initial_state(rows_in.size(0)))),
                  episodes, n)
        .squeeze(3);
  };

  torch::Tensor old_log_probs, old_values, advantages, returns;
  {
    torch::NoGradGuard no_grad;
    old_log_probs = policy(actor_in, e, unavailable).gather(3, actions.unsqueeze(3)).squeeze(3);
    old_values = value(critic_in, e);  // [E, T+1, N], critic scale
    auto values = options_.value_norm ? value_norm_->denormalize(old_values) : old_values;
    advantages = gae_advantages(reward.unsqueeze(2), terminated.unsqueeze(2), filled.unsqueeze(2),
                                values, options_.gamma, options_.gae_lambda);
    returns = advantages + values.slice(1, 0, steps);
    if (options_.value_norm) {
      value_norm_->update(returns, mask);
      returns = value_norm_->normalize(returns);
    }
    auto count = mask.sum().clamp_min(1.0);
    auto mean = (advantages * mask).sum() / count;
    auto var = (((advantages - mean) * mask).pow(2)).sum() / count;
    advantages = (advantages - mean) / (var.sqrt() + 1e-5);
    old_values = old_values.slice(1, 0, steps);
  }

  PpoLossOptions loss_options{options_.clip, options_.value_clip, options_.huber_delta};
  MetricRow sums;
  int64_t count = 0;
  std::vector<int64_t> order(static_cast<size_t>(e));
  std::iota(order.begin(), order.end(), 0);
  for (int64_t epoch = 0; epoch < options_.ppo_epochs; ++epoch) {
    std::shuffle(order.begin(), order.end(), rng_);
    const int64_t groups = std::min(options_.num_mini_batch, e);
    for (int64_t g = 0; g < groups; ++g) {
      std::vector<int64_t> episodes, rows;
      for (int64_t k = g; k < e; k += groups) episodes.push_back(order[static_cast<size_t>(k)]);
      for (int64_t ep : episodes)
        for (int64_t a = 0; a < n; ++a) rows.push_back(ep * n + a);
      auto ei = torch::tensor(episodes, torch::kInt64), ri = torch::tensor(rows, torch::kInt64);
      const int64_t m = static_cast<int64_t>(episodes.size());
      auto log_probs_all = policy(actor_in.index_select(0, ri), m, unavailable.index_select(0, ei));
      PpoLossInput in;
      in.log_probs = log_probs_all.gather(3, actions.index_select(0, ei).unsqueeze(3)).squeeze(3);
      in.entropy = -(log_probs_all.exp() * log_probs_all).sum(3);
      in.old_log_probs = old_log_probs.index_select(0, ei);
      in.advantages = advantages.index_select(0, ei);
      in.policy_mask = mask.index_select(0, ei);
      in.values = value(critic_in.index_select(0, ri).slice(1, 0, steps), m);
      in.old_values = old_values.index_select(0, ei);
      in.returns = returns.index_select(0, ei);
      in.value_mask = in.policy_mask;
      PpoLosses losses = ppo_losses(in, loss_options);

      ppo_step(losses, *actor_, *actor_optimizer_, *critic_, *critic_optimizer_,
               {options_.entropy_coef, options_.value_coef, options_.grad_clip}, sums);
      ++count;
    }
  }
  for (auto& [name, v] : sums) v /= static_cast<double>(count);
  ++updates_;
  return sums;
}

std::vector<MetricRow> Mappo::train(int64_t /*env_steps*/, int64_t /*episodes*/) {
  if (batch_.n_episodes == 0) return {};
  MetricRow row = update(batch_);
  batch_.n_episodes = 0;  // on-policy: each batch trains once
  return {row};
}

std::vector<std::string> Mappo::metric_names() const {
  return {"losses/policy_loss",     "losses/value_loss", "losses/entropy",
          "losses/approx_kl",       "losses/clipfrac",   "losses/actor_grad_norm",
          "losses/critic_grad_norm"};
}

void Mappo::save(torch::serialize::OutputArchive& archive) const {
  write_module(archive, "actor", *actor_);
  write_module(archive, "critic", *critic_);
  write_module(archive, "value_norm", *value_norm_);
  write_optimizer(archive, "actor_optimizer", *actor_optimizer_);
  write_optimizer(archive, "critic_optimizer", *critic_optimizer_);
  write_rng(archive, "rng", rng_);
  archive.write("updates", torch::tensor(updates_));
}

void Mappo::load(torch::serialize::InputArchive& archive) {
  read_module(archive, "actor", *actor_);
  read_module(archive, "critic", *critic_);
  read_module(archive, "value_norm", *value_norm_);
  read_optimizer(archive, "actor_optimizer", *actor_optimizer_);
  read_optimizer(archive, "critic_optimizer", *critic_optimizer_);
  read_rng(archive, "rng", rng_);
  torch::Tensor updates;
  archive.read("updates", updates);
  updates_ = updates.item<int64_t>();
}

std::vector<float> Mappo::parameter_snapshot() const {
  std::vector<float> out;
  append_parameters(*actor_, out);
  append_parameters(*critic_, out);
  return out;
}

}  // namespace utopia::algos
