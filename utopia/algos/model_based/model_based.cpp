#include "utopia/algos/model_based/model_based.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <numeric>
#include <optional>
#include <stdexcept>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include "modules/agent_id.h"
#include "utopia/algos/action_sampling.h"
#include "utopia/algos/data_parallel.h"
#include "utopia/algos/model_based/sequence_chunks.h"
#include "utopia/algos/ppo/gae.h"
#include "utopia/algos/ppo/masks.h"
#include "utopia/algos/ppo/ppo_update.h"
#include "utopia/algos/serialize.h"
#include "utopia/distributed/gradient_average.h"
#include "utopia/distributed/group.h"

namespace utopia::algos {

namespace {

constexpr uint64_t kGreedySeed = 0x5eed;
constexpr uint64_t kDiagnosticsSeed = 0xd1a6;

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// A rank may hold no imagination starts (they are drawn over all ranks' candidates).
double mean_or_zero(const torch::Tensor& x) {
  return x.numel() == 0 ? 0.0 : x.mean().item<double>();
}

torch::Tensor blob(const void* data, std::vector<int64_t> sizes, torch::Dtype dtype) {
  return torch::from_blob(const_cast<void*>(data), sizes, torch::TensorOptions().dtype(dtype));
}

std::vector<int64_t> agent_types(const envs::EnvSpec& spec) {
  std::vector<int64_t> types;
  std::map<std::string, int64_t> index;
  for (const auto& name : spec.agent_unit_types) {
    auto it = index.emplace(name, static_cast<int64_t>(index.size())).first;
    types.push_back(it->second);
  }
  return types;  // empty: one type per agent id
}

}  // namespace

ModelBased::ModelBased(const envs::EnvSpec& spec, ModelBasedOptions options, uint64_t seed)
    : options_(std::move(options)),
      n_agents_(spec.n_agents),
      n_actions_(spec.n_actions),
      obs_dim_(spec.obs_dim),
      limit_(spec.episode_limit),
      rng_(seed),
      generator_(at::make_generator<at::CPUGeneratorImpl>(seed ^ 0x9e3779b97f4a7c15ULL)),
      greedy_generator_(at::make_generator<at::CPUGeneratorImpl>(kGreedySeed)),
      diagnostics_generator_(at::make_generator<at::CPUGeneratorImpl>(kDiagnosticsSeed)),
      feature_groups_(envs::obs_feature_groups(spec)),
      replay_(data::EpisodeShape::of(spec), options_.replay_episodes,
              options_.diffusion.condition_on_global ? options_.world_model.deter : 0,
              options_.return_gamma) {
  const auto& wc = options_.world_model;
  PurifierShape ps;
  ps.n_agents = n_agents_;
  ps.obs_dim = obs_dim_;
  ps.n_actions = n_actions_;
  ps.global_context_dim = options_.diffusion.condition_on_global ? wc.deter : 0;
  ps.agent_type = agent_types(spec);
  ps.feature_entity = envs::obs_feature_entities(spec);
  purifier_ = make_purifier(options_, ps);
  world_model_ = WorldModel(wc, WorldModelShape{n_agents_, obs_dim_, n_actions_,
                                                options_.purifier == PurifierKind::shared_encoder});
  const auto& b = options_.behaviour;
  // The actor's input without the agent id: the observation it acts on, and with
  // actor_last_action the agent's last action.
  const int64_t acted_on = obs_dim_ + (b.actor_last_action ? n_actions_ : 0);
  actor_ = modules::PolicyNet(modules::PolicyNetOptions(acted_on + n_agents_, n_actions_)
                                  .hidden(b.hidden)
                                  .recurrent(false)
                                  .output_gain(0.01));
  critic_ = modules::PolicyNet(modules::PolicyNetOptions(world_model_->rssm->feature_dim(), 1)
                                   .hidden(b.hidden)
                                   .recurrent(false)
                                   .output_gain(1.0));
  value_norm_ = modules::ValueNormalizer();
  world_model_optimizer_ = std::make_unique<torch::optim::Adam>(
      world_model_->parameters(), torch::optim::AdamOptions(wc.lr).eps(1e-8));
  actor_optimizer_ = std::make_unique<torch::optim::Adam>(
      actor_->parameters(), torch::optim::AdamOptions(b.lr).eps(1e-5));
  critic_optimizer_ = std::make_unique<torch::optim::Adam>(
      critic_->parameters(), torch::optim::AdamOptions(b.critic_lr).eps(1e-5));
  real_episodes_ =
      RealEpisodes({n_agents_, acted_on, n_actions_, world_model_->rssm->feature_dim(), limit_});
  std::vector<torch::nn::Module*> acting;
  for (const auto& [name, module] : purifier_->modules()) acting.push_back(module);
  acting.push_back(world_model_.get());
  acting.push_back(actor_.get());
  greedy_average_ = WeightAverage(acting);
}

int64_t ModelBased::horizon() const {
  const auto& h = options_.horizon;
  if (h.mode == HorizonMode::fixed) return h.fixed;
  if (error_ema_ < 0) return h.min;
  const double progress = std::clamp(1.0 - error_ema_ / h.error_scale, 0.0, 1.0);
  return h.min + static_cast<int64_t>(std::llround(progress * static_cast<double>(h.max - h.min)));
}

void ModelBased::begin_episodes(int num_envs) {
  greedy_generator_.set_current_seed(kGreedySeed);
  act_envs_ = num_envs;
  act_step_ = 0;
  deter_ = torch::zeros({num_envs, options_.world_model.deter});
  stoch_ = torch::zeros({num_envs, world_model_->rssm->stoch_dim()});
  last_actions_.assign(static_cast<size_t>(num_envs * n_agents_), -1);
  const int64_t deter = options_.diffusion.condition_on_global ? options_.world_model.deter : 0;
  act_context_.assign(static_cast<size_t>(num_envs * (limit_ + 1) * deter), 0.0f);
  if (options_.behaviour.real_episodes > 0) real_episodes_.begin(num_envs);
}

bool ModelBased::greedy_batch(int64_t env_steps) const {
  const int64_t every = options_.behaviour.greedy_episodes_every;
  return every > 0 && env_steps >= options_.prefill_steps && batches_observed_ % every == every - 1;
}

void ModelBased::act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps,
                     bool explore, std::vector<int64_t>& actions) {
  const auto started = Clock::now();
  torch::NoGradGuard no_grad;
  // Evaluation, or a training batch played as evaluation plays (its randomness, if any,
  // from the acting generator).
  const bool greedy = !explore || greedy_batch(env_steps);
  std::optional<WeightAverage::Scope> averaged;
  if (greedy && options_.behaviour.greedy_weights == GreedyWeights::average)
    averaged.emplace(greedy_average_);
  if (greedy && options_.behaviour.greedy_weights == GreedyWeights::actor_average)
    averaged.emplace(greedy_average_, std::vector<torch::nn::Module*>{actor_.get()});
  const int64_t e = num_envs, n = n_agents_, deter = options_.world_model.deter;
  std::vector<float> prev(static_cast<size_t>(e * n * n_actions_), 0.0f);
  for (size_t r = 0; r < last_actions_.size(); ++r)
    if (last_actions_[r] >= 0)
      prev[r * static_cast<size_t>(n_actions_) + static_cast<size_t>(last_actions_[r])] = 1.0f;
  auto prev_one_hot = blob(prev.data(), {e, n, n_actions_}, torch::kFloat32);
  auto x0 = purifier_->normalizer()->normalize(blob(obs, {e, n, obs_dim_}, torch::kFloat32));
  auto h = world_model_->rssm->deter_step(deter_, stoch_, prev_one_hot.flatten(1)).contiguous();
  if (options_.diffusion.condition_on_global && act_step_ <= limit_) {
    const float* hp = h.data_ptr<float>();
    for (int64_t i = 0; i < e; ++i)
      std::copy(hp + i * deter, hp + (i + 1) * deter,
                act_context_.begin() + (i * (limit_ + 1) + act_step_) * deter);
  }
  at::Generator& gen = explore ? generator_ : greedy_generator_;
  const PurifyNoise purify_noise =
      greedy ? options_.behaviour.greedy_noise : options_.behaviour.explore_noise;
  const bool noise_free = purify_noise == PurifyNoise::none;
  const modules::BatchNoise noise = noise_free ? modules::BatchNoise::none() : gen;
  auto s_hat = purifier_->purify(x0, purifier_->context(prev_one_hot, h), noise);
  auto posterior = world_model_->rssm->posterior(h, world_model_->embed(s_hat));
  stoch_ = noise_free ? world_model_->rssm->mode(posterior)
                      : world_model_->rssm->sample(posterior, noise);
  deter_ = h;
  const bool record = options_.behaviour.real_episodes > 0;
  if (explore && env_steps < options_.prefill_steps) {
    std::vector<float> uniform(static_cast<size_t>(e * n * n_actions_), 0.0f);
    choose_masked_actions(uniform.data(), avail, e * n, n_actions_, true, rng_, probs_, actions);
    if (record) real_episodes_.discard();
  } else {
    auto seen = options_.behaviour.actor_input == ActorInput::decoded
                    ? world_model_->decode(world_model_->features(deter_, stoch_))
                    : s_hat;
    if (options_.behaviour.actor_last_action) seen = torch::cat({seen, prev_one_hot}, -1);
    auto logits =
        std::get<0>(actor_->forward(modules::append_agent_id(seen), torch::Tensor())).contiguous();
    choose_masked_actions(logits.data_ptr<float>(), avail, e * n, n_actions_, !greedy, rng_, probs_,
                          actions);
    if (record && greedy) real_episodes_.discard();
    if (record && !greedy) {
      auto unavailable = blob(avail, {e, n, n_actions_}, torch::kUInt8) == 0;
      auto taken = blob(actions.data(), {e, n, 1}, torch::kInt64);
      auto log_probs =
          masked_log_softmax(logits.view({e, n, n_actions_}), unavailable).gather(2, taken);
      real_episodes_.record(act_step_, seen, log_probs.squeeze(2),
                            world_model_->features(deter_, stoch_));
    }
  }
  std::copy(actions.begin(), actions.end(), last_actions_.begin());
  ++act_step_;
  act_seconds_ += ms_since(started) / 1000.0;
  ++act_calls_;
}

void ModelBased::observe(const data::EpisodeBatch& batch) {
  if (batch.n_episodes != act_envs_)
    throw std::logic_error("ModelBased::observe: the batch does not match the envs acted in");
  const std::vector<int64_t> slots = replay_.insert(batch, act_context_.data(), group_);
  ++batches_observed_;
  if (options_.behaviour.real_episodes > 0) real_episodes_.finish(batch);
  new_slots_.insert(new_slots_.end(), slots.begin(), slots.end());
  std::vector<int64_t> valid_rows;
  for (int64_t i = 0; i < batch.n_episodes; ++i)
    for (int64_t t = 0; t <= batch.length[static_cast<size_t>(i)]; ++t)
      valid_rows.push_back(i * (limit_ + 1) + t);
  auto obs = blob(batch.obs.data(), {batch.n_episodes * (limit_ + 1), n_agents_, obs_dim_},
                  torch::kFloat32);
  purifier_->normalizer()->update(obs.index_select(0, torch::tensor(valid_rows, torch::kInt64)),
                                  group_);
}

ModelBased::Sample ModelBased::sample_batch(const std::vector<int64_t>& slots) {
  Sample s;
  s.slots = slots;
  s.data = replay_.gather(slots);
  const int64_t b = s.data.obs.size(0), steps = s.data.actions.size(1);
  s.x0 = purifier_->normalizer()->normalize(s.data.obs);
  s.valid = torch::cat({torch::ones({b, 1}), s.data.filled}, 1);
  auto own = one_hot_actions(s.data.actions, n_actions_);
  auto prev_own = torch::cat({torch::zeros_like(own.slice(1, 0, 1)), own}, 1);
  auto h = replay_.context(slots, steps);
  s.context = purifier_->context(prev_own.flatten(0, 1), h.flatten(0, 1))
                  .view({b, steps + 1, n_agents_, -1});
  s.returns = replay_.returns(slots, steps);
  s.from_start = torch::ones({b});
  return s;
}

void ModelBased::cut_to_chunks(Sample& s) {
  const int64_t length = options_.world_model.sequence_length;
  const int64_t b = s.x0.size(0), steps = s.data.actions.size(1);
  if (length <= 0 || steps <= length) return;  // every episode fits whole
  const auto episode_steps = s.data.filled.sum(1).to(torch::kInt64).contiguous();
  std::vector<int64_t> offsets(static_cast<size_t>(b));
  for (int64_t i = 0; i < b; ++i)
    offsets[static_cast<size_t>(i)] =
        chunk_offset(episode_steps.data_ptr<int64_t>()[i], length, rng_);
  const auto offset = torch::tensor(offsets, torch::kInt64);
  for (auto* x :
       {&s.x0, &s.context, &s.valid, &s.real_return, &s.data.obs, &s.data.state, &s.data.avail})
    *x = cut_sequences(*x, offset, length + 1);
  for (auto* x : {&s.data.actions, &s.data.reward, &s.data.terminated, &s.data.filled, &s.returns})
    *x = cut_sequences(*x, offset, length);
  s.from_start = (offset == 0).to(torch::kFloat32);
}

std::pair<torch::Tensor, torch::Tensor> ModelBased::replay_rows(int64_t max_episodes) {
  Sample s = sample_batch(replay_.sample_slots(max_episodes, rng_));
  auto rows = s.valid.flatten().nonzero().squeeze(1);
  return {s.x0.flatten(0, 1).index_select(0, rows), s.context.flatten(0, 1).index_select(0, rows)};
}

void ModelBased::pad_to_steps(Sample& s, int64_t steps) {
  const int64_t extra = steps - s.data.actions.size(1);
  if (extra <= 0) return;
  const auto pad = [extra](torch::Tensor& x) {
    std::vector<int64_t> shape = x.sizes().vec();
    shape[1] = extra;
    x = torch::cat({x, torch::zeros(shape, x.options())}, 1);
  };
  for (auto* x :
       {&s.x0, &s.context, &s.valid, &s.real_return, &s.data.obs, &s.data.state, &s.data.avail,
        &s.data.actions, &s.data.reward, &s.data.terminated, &s.data.filled, &s.returns})
    pad(*x);
}

torch::Tensor ModelBased::purify_valid(const Sample& s, const modules::BatchNoise& noise) {
  const int64_t b = s.x0.size(0), l = s.x0.size(1);
  auto rows = s.valid.flatten().nonzero().squeeze(1);
  auto x0 = s.x0.flatten(0, 1).index_select(0, rows);
  auto ctx = s.context.flatten(0, 1).index_select(0, rows);
  auto out = torch::zeros_like(s.x0.flatten(0, 1));
  out.index_copy_(0, rows, purifier_->purify(x0, ctx, noise));
  return out.view({b, l, n_agents_, obs_dim_});
}

WorldModelBatch ModelBased::world_model_batch(const Sample& s, const torch::Tensor& s_hat) const {
  WorldModelBatch w;
  w.s_hat = s_hat;
  w.actions = one_hot_actions(s.data.actions, n_actions_);
  w.reward = s.data.reward;
  w.terminated = s.data.terminated;
  w.filled = s.data.filled;
  w.avail = s.data.avail.to(torch::kFloat32);
  return w;
}

modules::BatchNoise ModelBased::update_noise(modules::RowLayout layout) {
  return {update_generator(), std::move(layout)};
}

modules::PickedRows ModelBased::at_most_batch_rows(const torch::Tensor& rows,
                                                   const modules::RowLayout& layout) {
  // diffusion.batch_rows observation rows = batch_rows / N steps of all agents.
  const int64_t limit = std::max<int64_t>(1, options_.diffusion.batch_rows / n_agents_);
  const int64_t total = layout.total(rows.size(0));
  if (total <= limit) return {rows, layout};
  auto picked = modules::pick_rows(
      torch::randperm(total, update_generator(), torch::kInt64).slice(0, 0, limit), layout);
  picked.local = rows.index_select(0, picked.local);
  return picked;
}

modules::GuidanceBatch ModelBased::all_guidance_rows(const Sample& s) const {
  const int64_t steps = s.data.actions.size(1);
  modules::GuidanceBatch g;
  g.obs = s.x0.slice(1, 0, steps).flatten(0, 1);
  g.next_obs = s.x0.slice(1, 1, steps + 1).flatten(0, 1);
  g.joint_action = one_hot_actions(s.data.actions, n_actions_).flatten(2).flatten(0, 1);
  g.reward = (s.data.reward / replay_.reward_scale()).flatten();
  g.value_target = (s.returns / replay_.return_scale()).flatten();
  g.mask = s.data.filled.flatten();
  // The held-out split test's rows: the episodes in odd replay slots (a fixed half of the
  // replay, whole episodes, so a predictor cannot carry a distractor's run across).
  auto odd_slot = torch::tensor(s.slots, torch::kInt64).remainder(2).to(torch::kFloat32);
  g.held_out = odd_slot.unsqueeze(1).expand({odd_slot.size(0), steps}).flatten();
  return g;
}

modules::GuidanceBatch ModelBased::replay_guidance_batch(int64_t max_episodes) {
  return all_guidance_rows(sample_batch(replay_.sample_slots(max_episodes, rng_)));
}

modules::GuidanceBatch ModelBased::guidance_batch(const Sample& s) {
  modules::GuidanceBatch g = all_guidance_rows(s);
  const auto filled = g.mask.nonzero().squeeze(1);
  const modules::PickedRows picked = at_most_batch_rows(filled, rank_rows(filled.size(0), group_));
  for (auto* t :
       {&g.obs, &g.next_obs, &g.joint_action, &g.reward, &g.value_target, &g.mask, &g.held_out})
    *t = t->index_select(0, picked.local);
  if (const double q = options_.guidance.context_dropout; q > 0) {
    const modules::BatchNoise noise = update_noise(picked.layout);
    g.predictor_keep = noise.rand(g.obs.sizes().vec()).ge(q).to(torch::kFloat32);
    g.split_keep = noise.rand(g.obs.sizes().vec()).ge(q).to(torch::kFloat32);
  }
  if (options_.guidance.split_drop == modules::SplitDrop::sample) {
    // One draw per row and feature for all agents: the split is shared by an agent type
    // and purifies every agent's feature alike, so its test drops the feature for all of
    // them at once. Drawn per agent, the other agents' copy of a unit's features would
    // stand in for a dropped one (on 8m, 7 of them), and the test would price nothing.
    const int64_t rows = g.obs.size(0), features = g.obs.size(2);
    g.split_noise = update_noise(picked.layout).rand({rows, 1, features, 2});
  }
  if (options_.guidance.predictor_drop == modules::PredictorDrop::split) {
    // Shared by all agents, as the split's tests drop a feature (above).
    g.predictor_noise = update_noise(picked.layout).rand({g.obs.size(0), 1, g.obs.size(2), 2});
  }
  return g;
}

MetricRow ModelBased::evaluate_new_episodes(const std::vector<int64_t>& new_slots) {
  torch::NoGradGuard no_grad;
  std::vector<int64_t> slots(
      new_slots.end() - std::min<ptrdiff_t>(static_cast<ptrdiff_t>(new_slots.size()),
                                            options_.world_model.batch_size),
      new_slots.end());
  std::sort(slots.begin(), slots.end());
  slots.erase(std::unique(slots.begin(), slots.end()), slots.end());
  Sample s = sample_batch(slots);
  diagnostics_generator_.set_current_seed(kDiagnosticsSeed ^ static_cast<uint64_t>(model_updates_));
  MetricRow m;
  torch::Tensor s_hat;
  if (options_.horizon.mode == HorizonMode::dynamic) {
    // The horizon's own measurement draws from the training generator, as it always has.
    s_hat = purify_valid(s, generator_);
    const WorldModelBatch batch = world_model_batch(s, s_hat);
    double error = world_model_->one_step_error(batch, generator_);
    if (group_) error = group_->sum(error) / group_->size();  // one horizon for all ranks
    const double k = options_.world_model.eval_error_ema;
    error_ema_ = error_ema_ < 0 ? error : k * error_ema_ + (1 - k) * error;
    m["world_model/heldout_error"] = error_ema_;
  } else {
    s_hat = purify_valid(s, diagnostics_generator_);
  }
  WorldModelPass pass = world_model_->pass(world_model_batch(s, s_hat), diagnostics_generator_);
  for (const char* head : {"decoder_loss", "reward_loss", "cont_loss", "avail_loss", "kl"})
    m[std::string("heldout/") + head] = pass.metrics.at(std::string("world_model/") + head);
  return m;
}

MetricRow ModelBased::split_metrics() const {
  MetricRow m;
  const torch::Tensor split = purifier_->split_weights();  // [N, O, 3]
  if (!split.defined()) return m;
  for (const auto& group : feature_groups_) {
    auto mean = split.index_select(1, torch::tensor(group.features, torch::kInt64))
                    .mean(std::vector<int64_t>{0, 1});
    m["split/" + group.name + "/w_x"] = mean[0].item<double>();
    m["split/" + group.name + "/w_y"] = mean[1].item<double>();
    m["split/" + group.name + "/w_z"] = mean[2].item<double>();
  }
  return m;
}

MetricRow ModelBased::model_update(ImaginationStart& starts) {
  MetricRow m;
  Sample s =
      sample_batch(replay_.sample_slots(rank_share(options_.world_model.batch_size, group_), rng_));
  s.real_return =
      truncated_returns(s.data.reward * s.data.filled, options_.behaviour.ppo.gamma, horizon());
  cut_to_chunks(s);
  // Data parallel: every draw is made for the global batch (see modules::BatchNoise),
  // whose sequences are the ranks' in rank order, all padded to one length.
  if (group_) pad_to_steps(s, group_->max(s.data.actions.size(1)));
  const modules::RowLayout sequences = rank_rows(s.x0.size(0), group_);
  const auto valid_rows = s.valid.flatten().nonzero().squeeze(1);
  const modules::RowLayout valid = rank_rows(valid_rows.size(0), group_);
  auto t0 = Clock::now();
  {
    const modules::PickedRows rows = at_most_batch_rows(valid_rows, valid);
    auto x0 = s.x0.flatten(0, 1).index_select(0, rows.local);
    auto ctx = s.context.flatten(0, 1).index_select(0, rows.local);
    const modules::GuidanceBatch guidance = guidance_batch(s);
    for (const auto& [k, v] :
         purifier_->train_step(x0, ctx, guidance, update_noise(rows.layout), model_updates_))
      m[k] = v;
  }
  m["time/diffusion_guidance_ms"] = ms_since(t0);
  t0 = Clock::now();
  auto s_hat = purify_valid(s, update_noise(valid));
  m["time/purify_ms"] = ms_since(t0);
  t0 = Clock::now();
  WorldModelPass pass = world_model_->pass(world_model_batch(s, s_hat), update_noise(sequences));
  world_model_optimizer_->zero_grad();
  pass.loss.backward();
  if (group_)
    distributed::average_gradients(group_, world_model_->parameters(),
                                   pass.valid.sum().item<double>());
  m["world_model/grad_norm"] =
      torch::nn::utils::clip_grad_norm_(world_model_->parameters(), options_.world_model.grad_clip);
  world_model_optimizer_->step();
  m["world_model/loss"] = pass.loss.item<double>();
  for (const auto& [k, v] : pass.metrics) m[k] = v;
  m["time/world_model_ms"] = ms_since(t0);
  {
    torch::NoGradGuard no_grad;
    // Where it saw o_t, from an episode's start (a later chunk's states start from zero).
    replay_.refresh_context(s.slots, pass.sequence.deter, pass.valid * s.from_start.unsqueeze(1));
    // Imagination starts: non-terminal posterior states, drawn with replacement.
    auto candidates = (pass.valid * pass.cont_target).flatten().nonzero().squeeze(1);
    const modules::RowLayout all = rank_rows(candidates.size(0), group_);
    const modules::PickedRows picked = modules::pick_rows(
        torch::randint(0, all.total(candidates.size(0)), {options_.behaviour.starts},
                       update_generator(), torch::kInt64),
        all);
    auto pick = candidates.index_select(0, picked.local);
    starts.layout = picked.layout;
    starts.deter = pass.sequence.deter.flatten(0, 1).index_select(0, pick);
    starts.stoch = pass.sequence.stoch.flatten(0, 1).index_select(0, pick);
    starts.prev_action =
        pass.prev_action.flatten(0, 1).index_select(0, pick).view({-1, n_agents_, n_actions_});
    starts.real_return = s.real_return.flatten().index_select(0, pick);
  }
  ++model_updates_;
  return m;
}

MetricRow ModelBased::behaviour_update(const ImaginationStart& starts) {
  MetricRow m;
  const auto& b = options_.behaviour;
  auto t0 = Clock::now();
  const int64_t horizon_now = horizon();
  ImaginedBatch ib =
      imagine(world_model_, actor_, starts, {horizon_now, b.avail_threshold, b.actor_last_action},
              update_noise(starts.layout));
  m["time/imagination_ms"] = ms_since(t0);
  t0 = Clock::now();
  torch::Tensor advantages, returns, old_values, policy_mask;
  {
    torch::NoGradGuard no_grad;
    auto raw = std::get<0>(critic_->forward(ib.features, torch::Tensor())).squeeze(-1);  // [S, H+1]
    ValueTargets targets = value_targets(raw, ib.reward, ib.terminated, ib.alive);
    m["imagination/return"] = mean_or_zero(targets.raw_returns.select(1, 0));
    m["imagination/length"] = mean_or_zero(ib.alive.sum(1));
    m["imagination/reward"] =
        ((ib.reward * ib.alive).sum() / ib.alive.sum().clamp_min(1)).item<double>();
    m["diagnostics/imagined_return"] = mean_or_zero(
        truncated_returns(ib.reward * ib.alive, b.ppo.gamma, horizon_now).select(1, 0));
    m["diagnostics/real_return"] = mean_or_zero(starts.real_return);
    returns = targets.returns;
    old_values = raw.slice(1, 0, horizon_now);
    advantages = targets.advantages;
    policy_mask = active_agent_mask(ib.unavailable.logical_not()) * ib.alive.unsqueeze(2);
  }
  m["imagination/horizon"] = static_cast<double>(horizon_now);
  // PPO, or Dreamer's actor-critic as its special case: one step on the whole batch,
  // the ratio taken around the current policy and nothing clipped (REINFORCE).
  const bool ppo = b.algo == BehaviourAlgo::ppo;
  PpoData data;
  data.actor_inputs = ib.actor_inputs;
  data.unavailable = ib.unavailable;
  data.actions = ib.actions;
  if (ppo) data.old_log_probs = ib.log_probs;
  data.advantages = advantages.unsqueeze(2).expand_as(ib.log_probs);
  data.policy_mask = policy_mask;
  data.critic_inputs = ib.features.slice(1, 0, horizon_now);
  data.old_values = old_values;
  data.returns = returns;
  data.value_mask = ib.alive;
  // Each epoch a permutation of all ranks' starts, cut into `groups` contiguous
  // mini-batches; a rank trains on its starts in each (every rank takes every step,
  // each a collective, with none of its own if need be).
  const int64_t s = starts.layout.total(ib.actions.size(0));
  const int64_t groups = ppo ? std::min(b.ppo.num_mini_batch, s) : 1;
  auto mini_batches = [&](int64_t /*epoch*/) {
    auto order = torch::randperm(s, update_generator(), torch::kInt64);
    std::vector<torch::Tensor> out;
    for (int64_t g = 0; g < groups; ++g)
      out.push_back(
          modules::pick_rows(order.slice(0, g * s / groups, (g + 1) * s / groups), starts.layout)
              .local);
    return out;
  };
  PpoUpdateOptions update_options;
  update_options.epochs = ppo ? b.ppo.ppo_epochs : 1;
  update_options.loss = ppo_loss_options(b.ppo);
  if (!ppo) update_options.loss.clip = update_options.loss.value_clip = 1e9;
  update_options.step = ppo_step_options(b.ppo, last_env_steps_);
  update_options.step.group = group_;
  auto policy_log_probs = [&] {
    torch::NoGradGuard no_grad;
    return masked_log_softmax(std::get<0>(actor_->forward(ib.actor_inputs, torch::Tensor())),
                              ib.unavailable);
  };
  const torch::Tensor before = policy_log_probs();
  schedule_behaviour_lr();
  for (const auto& [k, v] : ppo_update(data, actor_, *actor_optimizer_, critic_, *critic_optimizer_,
                                       update_options, mini_batches))
    m[k] = v;
  {
    // KL(before || after) of the whole phase over the imagined agent-steps it trained on.
    torch::NoGradGuard no_grad;
    auto kl = (before.exp() * (before - policy_log_probs())).sum(-1);
    m["behaviour/phase_kl"] =
        ((kl * policy_mask).sum() / policy_mask.sum().clamp_min(1)).item<double>();
  }
  add_schedule_metrics(m, update_options.step.entropy_coef);
  if (b.advantage_scale == AdvantageScale::return_range)
    m["behaviour/return_scale"] = return_scale_.divisor();
  m["time/behaviour_ms"] = ms_since(t0);
  ++behaviour_updates_;
  return m;
}

void ModelBased::schedule_behaviour_lr(double scale) {
  const auto& b = options_.behaviour;
  // The rates never move (scale is 1 or fine_tune.lr_scale).
  if (b.ppo.lr_schedule == LrSchedule::constant && options_.fine_tune.lr_scale == 1.0) return;
  const double factor = lr_factor_at(b.ppo, last_env_steps_) * scale;
  set_learning_rate(*actor_optimizer_, b.lr * factor);
  set_learning_rate(*critic_optimizer_, b.critic_lr * factor);
}

void ModelBased::add_schedule_metrics(MetricRow& m, double entropy_coef) const {
  if (options_.behaviour.ppo.entropy_schedule != EntropySchedule::constant)
    m["losses/entropy_coef"] = entropy_coef;
  if (logs_actor_lr()) m["behaviour/actor_lr"] = learning_rate(*actor_optimizer_);
}

ModelBased::ValueTargets ModelBased::value_targets(const torch::Tensor& raw_values,
                                                   const torch::Tensor& reward,
                                                   const torch::Tensor& terminated,
                                                   const torch::Tensor& alive) {
  const auto& p = options_.behaviour.ppo;
  auto values = value_norm_->denormalize(raw_values);
  auto advantages = gae_advantages(reward, terminated, alive, values, p.gamma, p.gae_lambda);
  ValueTargets t;
  t.raw_returns = advantages + values.slice(1, 0, reward.size(1));
  value_norm_->update(t.raw_returns, alive, group_);
  t.returns = value_norm_->normalize(t.raw_returns);
  if (options_.behaviour.advantage_scale == AdvantageScale::return_range) {
    return_scale_.update(t.raw_returns, alive, group_);
    t.advantages = advantages / return_scale_.divisor();
  } else {
    t.advantages =
        masked_normalize(advantages, alive, group_, options_.behaviour.advantage_min_std);
  }
  return t;
}

MetricRow ModelBased::real_update(bool fine_tuning) {
  MetricRow m;
  const auto& b = options_.behaviour;
  const auto& f = options_.fine_tune;
  const auto t0 = Clock::now();
  const RealEpisodeBatch r = real_episodes_.take();
  const int64_t episodes = r.reward.size(0);
  torch::Tensor raw;
  ValueTargets targets;
  {
    torch::NoGradGuard no_grad;
    raw = std::get<0>(critic_->forward(r.features, torch::Tensor())).squeeze(-1);  // [E, T]
    // After a time-limit cut the last step's value stands in for V(s_T): acting never saw
    // s_T's model state. A terminal step does not bootstrap.
    auto next = torch::cat({raw, torch::zeros({episodes, 1})}, 1);
    next.scatter_(1, (r.last + 1).unsqueeze(1), raw.gather(1, r.last.unsqueeze(1)));
    targets = value_targets(next, r.reward, r.terminated, r.filled);
  }
  PpoData data;
  data.actor_inputs = modules::append_agent_id(r.actor_inputs);
  data.unavailable = r.unavailable;
  data.actions = r.actions;
  data.policy_mask = active_agent_mask(r.unavailable.logical_not()) * r.filled.unsqueeze(2);
  {
    // How far the actor moved since it acted: mean log pi_acting - log pi_now of the
    // actions taken (an estimate of KL(acting || now)).
    torch::NoGradGuard no_grad;
    auto now = masked_log_softmax(std::get<0>(actor_->forward(data.actor_inputs, torch::Tensor())),
                                  r.unavailable)
                   .gather(3, r.actions.unsqueeze(3))
                   .squeeze(3);
    m["real/acting_drift"] = ((r.log_probs - now) * data.policy_mask).sum().item<double>() /
                             data.policy_mask.sum().clamp_min(1).item<double>();
    data.old_log_probs = b.real_ratio == RealRatio::acting ? r.log_probs : now;
  }
  data.advantages = targets.advantages.unsqueeze(2).expand_as(r.log_probs);
  data.critic_inputs = r.features;
  data.old_values = raw;
  data.returns = targets.returns;
  data.value_mask = r.filled;
  // Ranks split their own episodes into as many mini-batches, as MAPPO's do.
  const int64_t groups = std::min(b.real_mini_batch, group_ ? group_->min(episodes) : episodes);
  auto mini_batches = [&](int64_t /*epoch*/) {
    auto order = torch::randperm(episodes, generator_, torch::kInt64);
    std::vector<torch::Tensor> out;
    for (int64_t g = 0; g < groups; ++g)
      out.push_back(order.slice(0, g * episodes / groups, (g + 1) * episodes / groups));
    return out;
  };
  PpoUpdateOptions update_options;
  update_options.epochs = fine_tuning ? f.real_epochs.value_or(b.real_epochs) : b.real_epochs;
  update_options.target_kl =
      fine_tuning ? f.real_target_kl.value_or(b.real_target_kl) : b.real_target_kl;
  update_options.loss = ppo_loss_options(b.ppo);
  update_options.step = ppo_step_options(b.ppo, last_env_steps_);
  update_options.step.group = group_;
  schedule_behaviour_lr(fine_tuning ? f.lr_scale : 1.0);
  for (const auto& [k, v] : ppo_update(data, actor_, *actor_optimizer_, critic_, *critic_optimizer_,
                                       update_options, mini_batches))
    m["real/" + k.substr(k.find('/') + 1)] = v;
  // Past the end no behaviour phase logs them.
  add_schedule_metrics(m, update_options.step.entropy_coef);
  m["real/episodes"] = static_cast<double>(episodes);
  m["real/return"] = (r.reward * r.filled).sum(1).mean().item<double>();
  m["time/real_ms"] = ms_since(t0);
  return m;
}

std::vector<MetricRow> ModelBased::train(int64_t env_steps, int64_t /*episodes*/) {
  std::vector<MetricRow> rows = train_batch(env_steps);
  // Once per completed batch (an interrupted one moves it when resumed and completed).
  if (!rows.empty() && !updates_pending()) update_greedy_average();
  return rows;
}

void ModelBased::update_greedy_average() {
  const auto steps = static_cast<double>(last_env_steps_ - greedy_average_env_steps_);
  greedy_average_.update(std::pow(0.5, steps / options_.behaviour.greedy_average_half_life));
  greedy_average_env_steps_ = last_env_steps_;
}

std::vector<MetricRow> ModelBased::train_batch(int64_t env_steps) {
  std::vector<MetricRow> rows;
  if (updates_pending()) {  // an interrupted call's (after a resume: the same batch's)
    run_plan(rows);
    if (updates_pending()) return rows;
  }
  const int64_t previous_env_steps = last_env_steps_;
  const int64_t new_steps = env_steps - previous_env_steps;
  last_env_steps_ = env_steps;
  if (env_steps < options_.prefill_steps || replay_.size() == 0) {
    new_slots_.clear();
    return rows;
  }
  if (options_.behaviour.real_episodes > 0) {
    // Data-parallel ranks update together, each on its own episodes (gradients averaged),
    // once every rank holds enough.
    const int64_t pending = real_episodes_.pending();
    const bool fine_tuning = options_.behaviour_updates_until > 0 &&
                             previous_env_steps >= options_.behaviour_updates_until;
    if ((group_ ? group_->min(pending) : pending) >= options_.behaviour.real_episodes)
      rows.push_back(real_update(fine_tuning));
  }
  // The new env steps up to `until` earn updates (until 0: all of them).
  auto steps_before = [&](int64_t until) {
    if (until == 0) return new_steps;
    return std::min(env_steps, until) - std::min(previous_env_steps, until);
  };
  model_credit_ += static_cast<double>(steps_before(options_.model_updates_until)) *
                   options_.model_updates_per_step;
  behaviour_credit_ += static_cast<double>(steps_before(options_.behaviour_updates_until)) *
                       options_.behaviour_updates_per_step;
  const auto n_model = static_cast<int64_t>(std::floor(model_credit_));
  if (n_model == 0) {  // behaviour phases wait for a world-model pass
    // Once the world model has stopped, no pass will test the new episodes.
    if (options_.model_updates_until > 0 && env_steps >= options_.model_updates_until)
      new_slots_.clear();
    add_act_time(rows);  // a real update's row, if any
    return rows;
  }
  model_credit_ -= static_cast<double>(n_model);
  const auto n_behaviour = static_cast<int64_t>(std::floor(behaviour_credit_));
  behaviour_credit_ -= static_cast<double>(n_behaviour);
  if (!new_slots_.empty()) {
    auto t0 = Clock::now();
    rows.push_back(evaluate_new_episodes(new_slots_));
    rows.back()["time/heldout_ms"] = ms_since(t0);
  }
  new_slots_.clear();
  plan_rounds_ = n_model;
  plan_phases_ = n_behaviour;
  plan_done_ = 0;
  run_plan(rows);
  add_act_time(rows);
  return rows;
}

void ModelBased::add_act_time(std::vector<MetricRow>& rows) {
  if (act_calls_ == 0 || rows.empty()) return;
  rows.front()["time/act_ms"] = 1000.0 * act_seconds_ / static_cast<double>(act_calls_);
  act_seconds_ = 0;
  act_calls_ = 0;
}

void ModelBased::run_plan(std::vector<MetricRow>& rows) {
  const int64_t n_model = plan_rounds_, n_behaviour = plan_phases_;
  for (; plan_done_ < n_model; ++plan_done_) {
    if (interrupt_ && interrupt_()) return;
    const int64_t i = plan_done_;
    ImaginationStart starts;
    rows.push_back(model_update(starts));
    const int64_t phases = n_behaviour * (i + 1) / n_model - n_behaviour * i / n_model;
    for (int64_t k = 0; k < phases; ++k) rows.push_back(behaviour_update(starts));
  }
  if (!rows.empty())
    for (const auto& [k, v] : split_metrics()) rows.back()[k] = v;
}

std::vector<std::string> ModelBased::metric_names() const {
  std::vector<std::string> names = {"world_model/loss",
                                    "world_model/decoder_loss",
                                    "world_model/reward_loss",
                                    "world_model/cont_loss",
                                    "world_model/avail_loss",
                                    "world_model/kl",
                                    "world_model/grad_norm",
                                    "world_model/heldout_error",
                                    "heldout/decoder_loss",
                                    "heldout/reward_loss",
                                    "heldout/cont_loss",
                                    "heldout/avail_loss",
                                    "heldout/kl",
                                    "imagination/horizon",
                                    "imagination/length",
                                    "imagination/return",
                                    "imagination/reward",
                                    "diagnostics/imagined_return",
                                    "diagnostics/real_return",
                                    "behaviour/phase_kl",
                                    "losses/policy_loss",
                                    "losses/value_loss",
                                    "losses/entropy",
                                    "losses/approx_kl",
                                    "losses/clipfrac",
                                    "losses/actor_grad_norm",
                                    "losses/critic_grad_norm",
                                    "time/act_ms",
                                    "time/diffusion_guidance_ms",
                                    "time/purify_ms",
                                    "time/world_model_ms",
                                    "time/imagination_ms",
                                    "time/behaviour_ms",
                                    "time/heldout_ms"};
  if (options_.behaviour.ppo.entropy_schedule != EntropySchedule::constant)
    names.push_back("losses/entropy_coef");
  if (options_.behaviour.real_episodes > 0)
    for (const char* name :
         {"real/policy_loss", "real/value_loss", "real/entropy", "real/approx_kl", "real/clipfrac",
          "real/actor_grad_norm", "real/critic_grad_norm", "real/episodes", "real/return",
          "real/acting_drift", "time/real_ms"})
      names.emplace_back(name);
  if (options_.behaviour.real_episodes > 0 &&
      (options_.behaviour.real_target_kl > 0 || options_.fine_tune.real_target_kl.value_or(0) > 0))
    names.emplace_back("real/gradient_steps");
  if (options_.behaviour.advantage_scale == AdvantageScale::return_range)
    names.emplace_back("behaviour/return_scale");
  if (logs_actor_lr()) names.emplace_back("behaviour/actor_lr");
  for (const auto& name : purifier_->metric_names()) names.push_back(name);
  if (purifier_->split_weights().defined())
    for (const auto& group : feature_groups_)
      for (const char* w : {"w_x", "w_y", "w_z"}) names.push_back("split/" + group.name + "/" + w);
  return names;
}

std::vector<std::pair<std::string, torch::nn::Module*>> ModelBased::all_modules() const {
  auto out = purifier_->modules();
  for (const auto& [name, m] :
       std::initializer_list<std::pair<const char*, const torch::nn::Module*>>{
           {"world_model", world_model_.get()},
           {"actor", actor_.get()},
           {"critic", critic_.get()},
           {"value_norm", value_norm_.get()}})
    out.emplace_back(name, const_cast<torch::nn::Module*>(m));
  return out;
}

std::vector<std::pair<std::string, torch::optim::Optimizer*>> ModelBased::all_optimizers() const {
  auto out = purifier_->optimizers();
  out.emplace_back("world_model_optimizer", world_model_optimizer_.get());
  out.emplace_back("actor_optimizer", actor_optimizer_.get());
  out.emplace_back("critic_optimizer", critic_optimizer_.get());
  return out;
}

void ModelBased::save(torch::serialize::OutputArchive& archive) const {
  for (const auto& [name, module] : all_modules()) write_module(archive, name, *module);
  for (const auto& [name, optimizer] : all_optimizers()) write_optimizer(archive, name, *optimizer);
  replay_.save(archive);
  write_rng(archive, "rng", rng_);
  archive.write("generator", generator_.get_state());
  if (group_) archive.write("shared_generator", shared_generator_.get_state());
  for (const auto& [name, value] : counters())
    archive.write(name, torch::tensor(*value, torch::kInt64));
  for (const auto& [name, value] : reals())
    archive.write(name, torch::tensor(*value, torch::kFloat64));
  for (const auto& [name, value] : plan())
    archive.write(name, torch::tensor(*value, torch::kInt64));
  archive.write("return_range", torch::tensor(return_scale_.range(), torch::kFloat64));
  archive.write("batches_observed", torch::tensor(batches_observed_, torch::kInt64));
  if (options_.behaviour.real_episodes > 0) real_episodes_.save(archive);
  greedy_average_.save(archive, "greedy_average");
  archive.write("greedy_average_env_steps",
                torch::tensor(greedy_average_env_steps_, torch::kInt64));
}

void ModelBased::load(torch::serialize::InputArchive& archive) {
  for (const auto& [name, module] : all_modules()) read_module(archive, name, *module);
  for (const auto& [name, optimizer] : all_optimizers()) read_optimizer(archive, name, *optimizer);
  replay_.load(archive);
  read_rng(archive, "rng", rng_);
  torch::Tensor state;
  archive.read("generator", state);
  generator_.set_state(state);
  if (group_) {
    torch::Tensor shared;
    archive.read("shared_generator", shared);
    shared_generator_.set_state(shared);
  }
  // A fresh tensor per key: reading into a defined tensor set_()s its storage and keeps
  // its dtype.
  for (const auto& [name, field] : counters()) {
    torch::Tensor value;
    archive.read(name, value);
    *field = value.item<int64_t>();
  }
  for (const auto& [name, field] : reals()) {
    torch::Tensor value;
    archive.read(name, value);
    *field = value.item<double>();
  }
  for (const auto& [name, field] : plan()) {  // checkpoints of earlier builds: no plan pending
    torch::Tensor value;
    *field = archive.try_read(name, value) ? value.item<int64_t>() : 0;
  }
  {  // checkpoints of earlier builds: no return scale yet
    torch::Tensor value;
    return_scale_.set_range(archive.try_read("return_range", value) ? value.item<double>() : -1);
  }
  {  // checkpoints of earlier builds: counted from 0 (behaviour.greedy_episodes_every's phase)
    torch::Tensor value;
    batches_observed_ = archive.try_read("batches_observed", value) ? value.item<int64_t>() : 0;
  }
  if (options_.behaviour.real_episodes > 0) real_episodes_.load(archive);
  // Checkpoints of earlier builds have no average: it restarts from the loaded weights.
  torch::Tensor average_steps;
  greedy_average_env_steps_ = greedy_average_.load(archive, "greedy_average") &&
                                      archive.try_read("greedy_average_env_steps", average_steps)
                                  ? average_steps.item<int64_t>()
                                  : last_env_steps_;
  new_slots_.clear();
}

std::vector<std::pair<std::string, int64_t*>> ModelBased::counters() const {
  auto* self = const_cast<ModelBased*>(this);
  return {{"last_env_steps", &self->last_env_steps_},
          {"model_updates", &self->model_updates_},
          {"behaviour_updates", &self->behaviour_updates_}};
}

std::vector<std::pair<std::string, int64_t*>> ModelBased::plan() const {
  auto* self = const_cast<ModelBased*>(this);
  return {{"plan_rounds", &self->plan_rounds_},
          {"plan_phases", &self->plan_phases_},
          {"plan_done", &self->plan_done_}};
}

std::vector<std::pair<std::string, double*>> ModelBased::reals() const {
  auto* self = const_cast<ModelBased*>(this);
  return {{"model_credit", &self->model_credit_},
          {"behaviour_credit", &self->behaviour_credit_},
          {"error_ema", &self->error_ema_}};
}

void ModelBased::join(distributed::Group& group) {
  group_ = &group;
  purifier_->join(group);
  std::vector<const torch::nn::Module*> modules;
  for (const auto& [name, module] : all_modules()) modules.push_back(module);
  take_first_rank_state(group, modules);
  std::vector<torch::Tensor> state = {generator_.get_state()};
  distributed::broadcast_from_first(&group, state);
  shared_generator_ = at::make_generator<at::CPUGeneratorImpl>();
  shared_generator_.set_state(state[0]);
}

std::vector<float> ModelBased::parameter_snapshot() const {
  std::vector<float> out;
  for (const auto& [name, module] : all_modules()) append_parameters(*module, out);
  return out;
}

}  // namespace utopia::algos
