#include "utopia/algos/mappo/mappo.h"

#include <algorithm>
#include <numeric>

#include <torch/torch.h>

#include "modules/agent_id.h"
#include "utopia/algos/action_sampling.h"
#include "utopia/algos/data_parallel.h"
#include "utopia/algos/mappo/chunking.h"
#include "utopia/algos/ppo/gae.h"
#include "utopia/algos/ppo/masks.h"
#include "utopia/algos/ppo/ppo_update.h"
#include "utopia/algos/serialize.h"
#include "utopia/distributed/group.h"

namespace utopia::algos {

namespace {

torch::Tensor blob(const void* data, std::vector<int64_t> sizes, torch::Dtype dtype) {
  return torch::from_blob(const_cast<void*>(data), sizes, torch::TensorOptions().dtype(dtype));
}

// [B*N, T, X] -> [B, T, N, X]
torch::Tensor to_btn(const torch::Tensor& rows, int64_t batch, int64_t agents) {
  return rows.view({batch, agents, rows.size(1), rows.size(2)}).permute({0, 2, 1, 3});
}

// [B, T, N, ...] -> [B*N, T, ...], row = b * N + agent (the layout of with_agent_id).
torch::Tensor per_row(const torch::Tensor& x) {
  auto sizes = x.sizes().vec();
  std::vector<int64_t> out{sizes[0] * sizes[2], sizes[1]};
  out.insert(out.end(), sizes.begin() + 3, sizes.end());
  return x.transpose(1, 2).reshape(out);
}

}  // namespace

Mappo::Mappo(const envs::EnvSpec& spec, MappoOptions options, uint64_t seed)
    : options_(options),
      n_agents_(spec.n_agents),
      n_actions_(spec.n_actions),
      obs_dim_(spec.obs_dim),
      state_dim_(spec.state_dim),
      rng_(seed) {
  const int64_t id = options_.agent_id ? n_agents_ : 0;
  actor_ = modules::PolicyNet(modules::PolicyNetOptions(obs_dim_ + id, n_actions_)
                                  .hidden(options_.hidden)
                                  .recurrent(options_.recurrent)
                                  .layer_norm_input(options_.layer_norm_input)
                                  .output_gain(0.01));
  critic_ = modules::PolicyNet(modules::PolicyNetOptions(critic_input_dim() + id, 1)
                                   .hidden(options_.hidden)
                                   .recurrent(options_.recurrent)
                                   .layer_norm_input(options_.layer_norm_input)
                                   .output_gain(1.0));
  value_norm_ = modules::ValueNormalizer();
  actor_optimizer_ = std::make_unique<torch::optim::Adam>(
      actor_->parameters(), torch::optim::AdamOptions(options_.lr).eps(options_.optim_eps));
  critic_optimizer_ = std::make_unique<torch::optim::Adam>(
      critic_->parameters(), torch::optim::AdamOptions(options_.critic_lr).eps(options_.optim_eps));
}

int64_t Mappo::critic_input_dim() const {
  switch (options_.critic_input) {
    case CriticInput::state:
      return state_dim_;
    case CriticInput::agent_specific:
      return state_dim_ + obs_dim_;
    case CriticInput::observation:
      return obs_dim_;
  }
  return 0;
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
  auto x = options_.agent_id ? modules::append_agent_id(per_agent) : per_agent;
  return x.permute({0, 2, 1, 3}).reshape({b * n_agents_, t, x.size(3)});
}

torch::Tensor Mappo::critic_inputs(const torch::Tensor& obs, const torch::Tensor& state) const {
  if (options_.critic_input == CriticInput::observation) return with_agent_id(obs);
  auto per_agent_state = state.unsqueeze(2).expand({-1, -1, n_agents_, -1});
  if (options_.critic_input == CriticInput::state) return with_agent_id(per_agent_state);
  return with_agent_id(torch::cat({per_agent_state, obs}, 3));
}

MetricRow Mappo::update(const data::EpisodeBatch& b, int64_t env_steps) {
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

  if (options_.ppo.lr_schedule != LrSchedule::constant) {
    const double factor = lr_factor_at(options_.ppo, env_steps);
    set_learning_rate(*actor_optimizer_, options_.lr * factor);
    set_learning_rate(*critic_optimizer_, options_.critic_lr * factor);
  }

  // Rows are (episode, agent) pairs, row = episode * N + agent; training units are rows
  // or, with data chunking, chunks of rows.
  const int64_t rows = e * n;
  const bool chunked =
      options_.recurrent && options_.data_chunk_length > 0 && options_.data_chunk_length < steps;
  const int64_t length = chunked ? options_.data_chunk_length : steps;
  auto actor_in = with_agent_id(obs.slice(1, 0, steps));  // [R, T, in]
  auto critic_in = critic_inputs(obs, state);             // [R, T+1, in]
  auto blocked = per_row(avail.logical_not());            // [R, T, A]
  auto row_actions = per_row(actions);                    // [R, T]

  torch::Tensor old_log_probs, old_values, advantages, returns, actor_h0, critic_h0;
  {
    torch::NoGradGuard no_grad;
    torch::Tensor logits, actor_states, values, critic_states;
    if (chunked) {
      std::tie(logits, actor_states) =
          actor_->forward_with_states(actor_in, actor_->initial_state(rows));
      std::tie(values, critic_states) =
          critic_->forward_with_states(critic_in, critic_->initial_state(rows));
      actor_h0 = chunk_initial_states(actor_states, length);
      critic_h0 = chunk_initial_states(critic_states.slice(1, 0, steps), length);
    } else {
      logits = std::get<0>(actor_->forward(actor_in, actor_->initial_state(rows)));
      values = std::get<0>(critic_->forward(critic_in, critic_->initial_state(rows)));
      actor_h0 = actor_->initial_state(rows);
      critic_h0 = critic_->initial_state(rows);
    }
    old_log_probs = masked_log_softmax(logits, blocked)
                        .gather(2, row_actions.unsqueeze(2))
                        .squeeze(2);                       // [R, T]
    auto critic_values = to_btn(values, e, n).squeeze(3);  // [E, T+1, N], critic scale
    auto team_values =
        options_.value_norm ? value_norm_->denormalize(critic_values) : critic_values;
    advantages = gae_advantages(reward.unsqueeze(2), terminated.unsqueeze(2), filled.unsqueeze(2),
                                team_values, options_.ppo.gamma, options_.ppo.gae_lambda);
    returns = advantages + team_values.slice(1, 0, steps);
    old_values = critic_values.slice(1, 0, steps);
    if (options_.value_norm) {
      const double old_mean = value_norm_->mean(), old_std = value_norm_->stddev();
      value_norm_->update(returns, mask, group_);
      if (options_.popart) {
        const double mean = value_norm_->mean(), std = value_norm_->stddev();
        modules::popart_rescale(critic_->head(), old_mean, old_std, mean, std);
        old_values = (old_values * old_std + (old_mean - mean)) / std;  // the critic's new scale
      }
      returns = value_norm_->normalize(returns);
    }
    advantages = masked_normalize(advantages, mask, group_);
  }

  auto units = [&](const torch::Tensor& per_row_tensor) {
    return chunked ? to_chunks(per_row_tensor, length) : per_row_tensor;
  };
  PpoData data;
  data.actor_inputs = units(actor_in);
  data.actor_h0 = actor_h0;
  data.unavailable = units(blocked);
  data.actions = units(row_actions);
  data.old_log_probs = units(old_log_probs);
  data.advantages = units(per_row(advantages));
  data.policy_mask = units(per_row(mask));  // [U, L]
  data.critic_inputs = units(critic_in.slice(1, 0, steps));
  data.critic_h0 = critic_h0;
  data.old_values = units(per_row(old_values));
  data.returns = units(per_row(returns));
  data.value_mask = data.policy_mask;
  std::vector<int64_t> kept;  // units with at least one active step
  {
    auto active = (data.policy_mask.sum(1) > 0).contiguous();
    const bool* a = active.data_ptr<bool>();
    for (int64_t u = 0; u < active.size(0); ++u)
      if (a[u]) kept.push_back(u);
  }
  // Each epoch shuffles the kept units; mini-batch g takes every groups-th of them.
  const int64_t n_kept = static_cast<int64_t>(kept.size());
  // Every rank takes the same number of steps (each is a collective): the fewest units
  // of any rank bound the mini-batches.
  const int64_t n_units = group_ ? group_->min(n_kept) : n_kept;
  const int64_t groups = std::min(options_.ppo.num_mini_batch, n_units);
  auto mini_batches = [&](int64_t /*epoch*/) {
    std::shuffle(kept.begin(), kept.end(), rng_);
    std::vector<torch::Tensor> out;
    for (int64_t g = 0; g < groups; ++g) {
      std::vector<int64_t> picked;
      for (int64_t k = g; k < n_kept; k += groups) picked.push_back(kept[static_cast<size_t>(k)]);
      out.push_back(torch::tensor(picked, torch::kInt64));
    }
    return out;
  };
  PpoUpdateOptions update_options;
  update_options.epochs = n_units > 0 ? options_.ppo.ppo_epochs : 0;
  update_options.loss = ppo_loss_options(options_.ppo);
  update_options.step = ppo_step_options(options_.ppo, env_steps);
  update_options.step.group = group_;
  MetricRow sums = ppo_update(data, actor_, *actor_optimizer_, critic_, *critic_optimizer_,
                              update_options, mini_batches);
  if (options_.ppo.lr_schedule != LrSchedule::constant)
    sums["losses/actor_lr"] = learning_rate(*actor_optimizer_);
  if (options_.ppo.entropy_schedule != EntropySchedule::constant)
    sums["losses/entropy_coef"] = update_options.step.entropy_coef;
  ++updates_;
  return sums;
}

std::vector<MetricRow> Mappo::train(int64_t env_steps, int64_t /*episodes*/) {
  if (batch_.n_episodes == 0) return {};
  MetricRow row = update(batch_, env_steps);
  batch_.n_episodes = 0;  // on-policy: each batch trains once
  return {row};
}

std::vector<std::string> Mappo::metric_names() const {
  std::vector<std::string> names = {
      "losses/policy_loss", "losses/value_loss",      "losses/entropy",         "losses/approx_kl",
      "losses/clipfrac",    "losses/actor_grad_norm", "losses/critic_grad_norm"};
  if (options_.ppo.lr_schedule != LrSchedule::constant) names.push_back("losses/actor_lr");
  if (options_.ppo.entropy_schedule != EntropySchedule::constant)
    names.push_back("losses/entropy_coef");
  return names;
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

void Mappo::join(distributed::Group& group) {
  group_ = &group;
  take_first_rank_state(group, {actor_.get(), critic_.get(), value_norm_.get()});
}

std::vector<float> Mappo::parameter_snapshot() const {
  std::vector<float> out;
  append_parameters(*actor_, out);
  append_parameters(*critic_, out);
  return out;
}

}  // namespace utopia::algos
