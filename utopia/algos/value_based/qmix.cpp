#include "utopia/algos/value_based/qmix.h"

#include <algorithm>

#include <fmt/format.h>
#include <torch/torch.h>

#include "modules/agent_id.h"
#include "utopia/algos/data_parallel.h"
#include "utopia/algos/serialize.h"
#include "utopia/algos/value_based/td_lambda.h"
#include "utopia/core/errors.h"
#include "utopia/distributed/gradient_average.h"

namespace utopia::algos {

namespace {

// PyMARL masks unavailable actions with this before a max.
constexpr double kMaskedQ = -9999999.0;

}  // namespace

Qmix::Qmix(const envs::EnvSpec& spec, QmixOptions options, uint64_t seed)
    : options_(std::move(options)),
      n_agents_(spec.n_agents),
      n_actions_(spec.n_actions),
      obs_dim_(spec.obs_dim),
      state_dim_(spec.state_dim),
      buffer_(data::EpisodeShape::of(spec), options_.buffer_size),
      rng_(seed) {
  modules::RecurrentAgentOptions agent_options{input_dim(), n_actions_, options_.rnn_hidden};
  agent_ = modules::RecurrentAgent(agent_options);
  target_agent_ = modules::RecurrentAgent(agent_options);
  blend_parameters(*agent_, *target_agent_, 1.0);
  for (auto& p : agent_->parameters()) parameters_.push_back(p);
  if (options_.mixer == "qmix") {
    modules::QmixMixerOptions mixer_options{n_agents_, state_dim_, options_.mixing_embed,
                                            options_.hypernet_hidden};
    mixer_ = modules::QmixMixer(mixer_options);
    target_mixer_ = modules::QmixMixer(mixer_options);
    blend_parameters(*mixer_, *target_mixer_, 1.0);
    for (auto& p : mixer_->parameters()) parameters_.push_back(p);
  }
  for (auto& p : target_agent_->parameters()) p.set_requires_grad(false);
  if (target_mixer_)
    for (auto& p : target_mixer_->parameters()) p.set_requires_grad(false);
  if (options_.optimizer == "adam") {
    optimizer_ = std::make_unique<torch::optim::Adam>(
        parameters_, torch::optim::AdamOptions(options_.lr).eps(options_.optim_eps));
  } else {
    optimizer_ = std::make_unique<torch::optim::RMSprop>(parameters_,
                                                         torch::optim::RMSpropOptions(options_.lr)
                                                             .alpha(options_.optim_alpha)
                                                             .eps(options_.optim_eps));
  }
}

int64_t Qmix::input_dim() const {
  return obs_dim_ + (options_.obs_agent_id ? n_agents_ : 0) +
         (options_.obs_last_action ? n_actions_ : 0);
}

void Qmix::begin_episodes(int num_envs) {
  hidden_ = agent_->initial_state(num_envs * n_agents_);
  last_actions_.assign(static_cast<size_t>(num_envs * n_agents_), -1);
}

void Qmix::act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps,
               bool explore, std::vector<int64_t>& actions) {
  const int64_t rows = num_envs * n_agents_, in = input_dim();
  // Inputs built on the CPU side in one buffer: obs | agent id | last action.
  act_inputs_.assign(static_cast<size_t>(rows * in), 0.0f);
  for (int64_t r = 0; r < rows; ++r) {
    float* row = act_inputs_.data() + r * in;
    std::copy(obs + r * obs_dim_, obs + (r + 1) * obs_dim_, row);
    int64_t offset = obs_dim_;
    if (options_.obs_agent_id) {
      row[offset + r % n_agents_] = 1.0f;
      offset += n_agents_;
    }
    if (options_.obs_last_action && last_actions_[static_cast<size_t>(r)] >= 0)
      row[offset + last_actions_[static_cast<size_t>(r)]] = 1.0f;
  }
  torch::Tensor q;
  {
    torch::NoGradGuard no_grad;
    auto inputs = torch::from_blob(act_inputs_.data(), {rows, 1, in});
    std::tie(q, hidden_) = agent_->forward(inputs, hidden_);
    q = q.contiguous();
  }
  const float* qs = q.data_ptr<float>();
  const double epsilon = explore ? epsilon_at(options_, env_steps) : 0.0;
  std::uniform_real_distribution<double> coin(0.0, 1.0);
  actions.resize(static_cast<size_t>(rows));
  for (int64_t r = 0; r < rows; ++r) {
    const uint8_t* legal = avail + r * n_actions_;
    const float* row_q = qs + r * n_actions_;
    int64_t choice = -1;
    if (explore && coin(rng_) < epsilon) {
      int count = 0;
      for (int64_t a = 0; a < n_actions_; ++a) count += legal[a] ? 1 : 0;
      int pick = std::uniform_int_distribution<int>(0, std::max(0, count - 1))(rng_);
      for (int64_t a = 0; a < n_actions_ && choice < 0; ++a)
        if (legal[a] && pick-- == 0) choice = a;
    } else {
      for (int64_t a = 0; a < n_actions_; ++a)
        if (legal[a] && (choice < 0 || row_q[a] > row_q[choice])) choice = a;
    }
    if (choice < 0) choice = 0;  // no action available: the env will say so
    actions[static_cast<size_t>(r)] = choice;
    last_actions_[static_cast<size_t>(r)] = choice;
  }
}

void Qmix::observe(const data::EpisodeBatch& batch) { buffer_.insert(batch); }

torch::Tensor Qmix::sequence_inputs(const torch::Tensor& obs, const torch::Tensor& actions) const {
  const int64_t b = obs.size(0), t = obs.size(1);
  std::vector<torch::Tensor> parts{obs};
  if (options_.obs_agent_id) parts.push_back(modules::agent_id_one_hot({b, t}, n_agents_));
  if (options_.obs_last_action) {
    auto previous = torch::zeros({b, t, n_agents_, n_actions_});
    if (t > 1) previous.slice(1, 1, t).scatter_(3, actions.slice(1, 0, t - 1).unsqueeze(3), 1.0);
    parts.push_back(previous);
  }
  return torch::cat(parts, 3).permute({0, 2, 1, 3}).reshape({b * n_agents_, t, input_dim()});
}

torch::Tensor Qmix::mix(modules::QmixMixer& mixer, const torch::Tensor& qs,
                        const torch::Tensor& states) {
  if (options_.mixer == "qmix") return mixer->forward(qs, states).squeeze(-1);
  if (options_.mixer == "vdn") return qs.sum(-1);
  return qs;  // IQL: each agent learns alone from the team reward
}

MetricRow Qmix::update(const data::EpisodeTensors& b, int64_t env_steps) {
  const int64_t batch = b.obs.size(0), steps = b.actions.size(1);
  auto inputs = sequence_inputs(b.obs, b.actions);
  auto h0 = agent_->initial_state(batch * n_agents_);
  auto to_bt = [&](const torch::Tensor& q) {  // [B*N, T+1, A] -> [B, T+1, N, A]
    return q.view({batch, n_agents_, steps + 1, n_actions_}).permute({0, 2, 1, 3});
  };
  auto q = to_bt(std::get<0>(agent_->forward(inputs, h0)));
  auto chosen = q.slice(1, 0, steps).gather(3, b.actions.unsqueeze(3)).squeeze(3);  // [B, T, N]

  torch::Tensor targets;
  {
    torch::NoGradGuard no_grad;
    auto target_q = to_bt(std::get<0>(target_agent_->forward(inputs, h0)));
    auto unavailable = b.avail.logical_not();
    torch::Tensor target_max;
    if (options_.double_q) {
      auto best = q.detach().masked_fill(unavailable, kMaskedQ).argmax(3, /*keepdim=*/true);
      target_max = target_q.gather(3, best).squeeze(3);
    } else {
      target_max = std::get<0>(target_q.masked_fill(unavailable, kMaskedQ).max(3));
    }
    auto target_values = mix(target_mixer_, target_max, b.state);  // [B, T+1] or [B, T+1, N]
    bool per_agent = options_.mixer == "none";
    auto expand = [&](const torch::Tensor& x) { return per_agent ? x.unsqueeze(-1) : x; };
    targets = td_lambda_targets(expand(b.reward), expand(b.terminated), expand(b.filled),
                                target_values, options_.gamma, options_.td_lambda);
  }
  auto chosen_values = mix(mixer_, chosen, b.state.slice(1, 0, steps));
  auto mask = options_.mixer == "none" ? b.filled.unsqueeze(-1).expand_as(chosen_values) : b.filled;
  auto td = (chosen_values - targets) * mask;
  auto count = mask.sum();
  auto loss = td.pow(2).sum() / count;

  optimizer_->zero_grad();
  loss.backward();
  if (group_) distributed::average_gradients(group_, parameters_, count.item<double>());
  double grad_norm = torch::nn::utils::clip_grad_norm_(parameters_, options_.grad_clip);
  optimizer_->step();
  ++updates_;
  if (options_.target_tau > 0) {
    blend_parameters(*agent_, *target_agent_, options_.target_tau);
    if (mixer_) blend_parameters(*mixer_, *target_mixer_, options_.target_tau);
  }

  MetricRow row;
  row["losses/q_loss"] = loss.item<double>();
  row["losses/td_error"] = (td.abs().sum() / count).item<double>();
  row["losses/grad_norm"] = grad_norm;
  row["charts/q_taken_mean"] = ((chosen_values * mask).sum() / count).item<double>();
  row["charts/target_mean"] = ((targets * mask).sum() / count).item<double>();
  row["charts/epsilon"] = epsilon_at(options_, env_steps);
  return row;
}

std::vector<MetricRow> Qmix::train(int64_t env_steps, int64_t episodes) {
  std::vector<MetricRow> rows;
  // Data parallel: each rank samples its share of the batch from its own replay (all
  // ranks fill theirs at the same pace, so they become ready together).
  const int64_t batch_size = rank_share(options_.batch_size, group_);
  if (!buffer_.can_sample(batch_size)) return rows;
  for (int64_t i = 0; i < options_.updates_per_batch; ++i)
    rows.push_back(update(buffer_.sample(batch_size, rng_), env_steps));
  if (options_.target_tau <= 0 &&
      episodes - last_target_update_episode_ >= options_.target_update_interval) {
    blend_parameters(*agent_, *target_agent_, 1.0);
    if (mixer_) blend_parameters(*mixer_, *target_mixer_, 1.0);
    last_target_update_episode_ = episodes;
  }
  return rows;
}

std::vector<std::string> Qmix::metric_names() const {
  return {"losses/td_error",     "losses/q_loss",      "losses/grad_norm",
          "charts/q_taken_mean", "charts/target_mean", "charts/epsilon"};
}

void Qmix::save(torch::serialize::OutputArchive& archive) const {
  write_module(archive, "agent", *agent_);
  write_module(archive, "target_agent", *target_agent_);
  if (mixer_) {
    write_module(archive, "mixer", *mixer_);
    write_module(archive, "target_mixer", *target_mixer_);
  }
  write_optimizer(archive, "optimizer", *optimizer_);
  torch::serialize::OutputArchive buffer;
  buffer_.save(buffer);
  archive.write("buffer", buffer);
  write_rng(archive, "rng", rng_);
  archive.write("updates", torch::tensor(updates_));
  archive.write("last_target_update_episode", torch::tensor(last_target_update_episode_));
}

void Qmix::load(torch::serialize::InputArchive& archive) {
  read_module(archive, "agent", *agent_);
  read_module(archive, "target_agent", *target_agent_);
  if (mixer_) {
    read_module(archive, "mixer", *mixer_);
    read_module(archive, "target_mixer", *target_mixer_);
  }
  read_optimizer(archive, "optimizer", *optimizer_);
  torch::serialize::InputArchive buffer;
  archive.read("buffer", buffer);
  buffer_.load(buffer);
  read_rng(archive, "rng", rng_);
  torch::Tensor updates, last_target;
  archive.read("updates", updates);
  archive.read("last_target_update_episode", last_target);
  updates_ = updates.item<int64_t>();
  last_target_update_episode_ = last_target.item<int64_t>();
}

void Qmix::join(distributed::Group& group) {
  group_ = &group;
  take_first_rank_state(group, {agent_.get(), target_agent_.get(), mixer_ ? mixer_.get() : nullptr,
                                target_mixer_ ? target_mixer_.get() : nullptr});
}

std::vector<float> Qmix::parameter_snapshot() const {
  std::vector<float> out;
  append_parameters(*agent_, out);
  append_parameters(*target_agent_, out);
  if (mixer_) {
    append_parameters(*mixer_, out);
    append_parameters(*target_mixer_, out);
  }
  return out;
}

}  // namespace utopia::algos
