#include "modules/guidance_model.h"

#include <algorithm>
#include <stdexcept>

#include <torch/torch.h>

#include "modules/agent_id.h"

namespace utopia::modules {

GuidanceModelImpl::GuidanceModelImpl(GuidanceModelOptions o) : options_(o) {
  std::vector<int64_t> types = o.agent_type;
  if (types.empty())
    for (int64_t i = 0; i < o.n_agents; ++i) types.push_back(i);
  const int64_t n_types = *std::max_element(types.begin(), types.end()) + 1;
  agent_type_ = register_buffer("agent_type", torch::tensor(types, torch::kInt64));
  int64_t ties = o.obs_dim;
  if (!o.feature_tie.empty()) {
    if (static_cast<int64_t>(o.feature_tie.size()) != o.obs_dim)
      throw std::invalid_argument("GuidanceModel: feature_tie needs one entry per feature");
    if (*std::min_element(o.feature_tie.begin(), o.feature_tie.end()) < 0)
      throw std::invalid_argument("GuidanceModel: feature_tie has a negative index");
    ties = *std::max_element(o.feature_tie.begin(), o.feature_tie.end()) + 1;
    std::vector<bool> used(static_cast<size_t>(ties), false);
    for (int64_t t : o.feature_tie) used[static_cast<size_t>(t)] = true;
    if (std::find(used.begin(), used.end(), false) != used.end())
      throw std::invalid_argument("GuidanceModel: feature_tie leaves a split index unused");
    // Registered only when tied, so untied checkpoints keep their layout.
    feature_tie_ = register_buffer("feature_tie", torch::tensor(o.feature_tie, torch::kInt64));
  }
  auto logits = torch::zeros({n_types, ties, 3});
  logits.select(2, 0).fill_(o.initial_x_logit);
  split_logits_ = register_parameter("split_logits", logits);
  const int64_t n = o.n_agents, joint = o.n_agents * o.n_actions;
  transition_ = register_module("transition",
                                Mlp(MlpOptions(o.obs_dim + joint + n, o.obs_dim).hidden(o.hidden)));
  reward_ = register_module("reward", Mlp(MlpOptions(n * o.obs_dim + joint, 1).hidden(o.hidden)));
  value_ = register_module("value", Mlp(MlpOptions(n * o.obs_dim, 1).hidden(o.hidden)));
}

std::vector<torch::Tensor> GuidanceModelImpl::predictor_parameters() const {
  std::vector<torch::Tensor> p;
  for (const auto* m : {&transition_, &reward_, &value_}) {
    auto q = (*m)->parameters();
    p.insert(p.end(), q.begin(), q.end());
  }
  return p;
}

torch::Tensor GuidanceModelImpl::agent_weights() const {
  auto w = torch::softmax(split_logits_, 2).index_select(0, agent_type_);
  return feature_tie_.defined() ? w.index_select(1, feature_tie_) : w;
}

torch::Tensor GuidanceModelImpl::noise_weight() const {
  auto w = agent_weights();
  return w.select(2, 1) + w.select(2, 2);
}

torch::Tensor GuidanceModelImpl::transition(const torch::Tensor& obs,
                                            const torch::Tensor& joint_action) {
  const int64_t b = obs.size(0), n = options_.n_agents;
  auto id = agent_id_one_hot({b}, n);
  auto a = joint_action.unsqueeze(1).expand({b, n, joint_action.size(1)});
  return transition_->forward(torch::cat({obs, a, id}, 2));
}

torch::Tensor GuidanceModelImpl::reward(const torch::Tensor& obs,
                                        const torch::Tensor& joint_action) {
  return reward_->forward(torch::cat({obs.flatten(1), joint_action}, 1)).squeeze(1);
}

torch::Tensor GuidanceModelImpl::value(const torch::Tensor& obs) {
  return value_->forward(obs.flatten(1)).squeeze(1);
}

namespace {

torch::Tensor masked_mean(const torch::Tensor& per_row, const torch::Tensor& mask) {
  return (per_row * mask).sum() / mask.sum().clamp_min(1.0);
}

}  // namespace

torch::Tensor GuidanceModelImpl::split_rows(const GuidanceBatch& in) const {
  if (options_.split_test != SplitTest::held_out) return in.mask;
  if (!in.held_out.defined())
    throw std::invalid_argument("GuidanceModel: the held-out split test needs batch.held_out");
  return in.mask * in.held_out;
}

PredictorErrors GuidanceModelImpl::errors_with(const GuidanceBatch& in, const torch::Tensor& keep) {
  const auto rows = split_rows(in);
  const auto obs = keep * in.obs;
  PredictorErrors out;
  out.transition =
      masked_mean((transition(obs, in.joint_action) - in.next_obs).pow(2).sum({1, 2}), rows)
          .item<double>();
  out.reward = masked_mean((reward(obs, in.joint_action) - in.reward).pow(2), rows).item<double>();
  out.value = masked_mean((value(obs) - in.value_target).pow(2), rows).item<double>();
  out.rows = rows.sum().item<double>();
  return out;
}

GuidanceLosses GuidanceModelImpl::losses(const GuidanceBatch& in) {
  GuidanceLosses out;
  const bool held_out = options_.split_test == SplitTest::held_out;
  const auto split_rows = this->split_rows(in);
  const auto predictor_rows = held_out ? in.mask * (1 - in.held_out) : in.mask;

  // Predictors: accuracy on the full observations (or on the split's drops).
  if ((in.predictor_keep.defined() || in.split_keep.defined()) && !held_out)
    throw std::invalid_argument("GuidanceModel: random contexts need the held-out split test");
  if (options_.predictor_drop == PredictorDrop::split && !held_out)
    throw std::invalid_argument("GuidanceModel: the split's drops need the held-out split test");
  auto w = agent_weights().unsqueeze(0);  // [1, N, O, 3]
  auto keep_without_y = w.select(3, 0) + w.select(3, 2);
  auto keep_without_z = w.select(3, 0) + w.select(3, 1);
  const double most = 1 - options_.drop_floor;  // the sampled drops' largest keep probability
  auto t_obs = in.obs;
  auto rv_obs = in.predictor_keep.defined() ? in.obs * in.predictor_keep : in.obs;
  if (options_.predictor_drop == PredictorDrop::split) {
    if (!in.predictor_noise.defined())
      throw std::invalid_argument("GuidanceModel: the split's drops need batch.predictor_noise");
    if (in.predictor_keep.defined())
      throw std::invalid_argument("GuidanceModel: the split's drops exclude random contexts");
    const double q = options_.predictor_drop_fraction;
    const auto keep = [&](const torch::Tensor& split_keep, const torch::Tensor& draw) {
      auto p = most * split_keep.detach();
      if (q != 1.0) p = 1 - q * (1 - p);  // q = 1 keeps the full drops bit for bit
      return in.obs * draw.lt(p).to(in.obs.scalar_type());
    };
    t_obs = keep(keep_without_y, in.predictor_noise.select(3, 0));
    rv_obs = keep(keep_without_z, in.predictor_noise.select(3, 1));
  }
  auto t_full = transition(t_obs, in.joint_action);
  auto r_full = reward(rv_obs, in.joint_action);
  auto v_full = value(rv_obs);
  auto t_loss = masked_mean((t_full - in.next_obs).pow(2).sum({1, 2}), predictor_rows);
  auto r_loss = masked_mean((r_full - in.reward).pow(2), predictor_rows);
  auto v_loss = masked_mean((v_full - in.value_target).pow(2), predictor_rows);
  out.predictors = t_loss + r_loss + v_loss;

  // Split: what the predictors lose when a part is dropped, measured against their own
  // full-observation outputs held fixed (divergence) or against the real targets.
  const auto t_target = held_out ? in.next_obs : t_full.detach();
  const auto r_target = held_out ? in.reward : r_full.detach();
  const auto v_target = held_out ? in.value_target : v_full.detach();
  if (options_.split_drop == SplitDrop::sample) {
    if (!in.split_noise.defined())
      throw std::invalid_argument("GuidanceModel: sampled drops need batch.split_noise");
    // Binary concrete: sigmoid((logit p + logit u) / t) is near 1 with probability p.
    const auto gate = [t = options_.gate_temperature](const torch::Tensor& p,
                                                      const torch::Tensor& u) {
      const auto q = p.clamp(1e-6, 1 - 1e-6), v = u.clamp(1e-6, 1 - 1e-6);
      return torch::sigmoid((torch::log(q / (1 - q)) + torch::log(v / (1 - v))) / t);
    };
    keep_without_y = gate(most * keep_without_y, in.split_noise.select(3, 0));
    keep_without_z = gate(most * keep_without_z, in.split_noise.select(3, 1));
  }
  auto y_term = masked_mean(
      (transition(keep_without_y * in.obs, in.joint_action) - t_target).pow(2).sum({1, 2}),
      split_rows);
  auto z_obs = keep_without_z * (in.split_keep.defined() ? in.obs * in.split_keep : in.obs);
  auto z_term = masked_mean(
      (reward(z_obs, in.joint_action) - r_target).pow(2) + (value(z_obs) - v_target).pow(2),
      split_rows);
  auto bottleneck = options_.beta * w.select(3, 0).sum();
  out.split = y_term + z_term + bottleneck;
  out.transition = t_loss.item<double>();
  out.reward = r_loss.item<double>();
  out.value = v_loss.item<double>();
  out.bottleneck = bottleneck.item<double>();
  out.predictor_rows = predictor_rows.sum().item<double>();
  out.split_rows = split_rows.sum().item<double>();
  return out;
}

torch::Tensor purity_log_prob(const torch::Tensor& x, const torch::Tensor& noise_weight) {
  return -(noise_weight * x.pow(2)).sum(-1);
}

torch::Tensor purity_gradient(const torch::Tensor& x, const torch::Tensor& noise_weight) {
  return -2.0 * noise_weight * x;
}

}  // namespace utopia::modules
