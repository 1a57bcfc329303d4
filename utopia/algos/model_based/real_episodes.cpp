#include "utopia/algos/model_based/real_episodes.h"

#include <algorithm>
#include <string>

#include <torch/torch.h>

#include "utopia/core/errors.h"
#include "utopia/data/episode_batch.h"

namespace utopia::algos {

namespace {

torch::Tensor copy_of(const void* data, std::vector<int64_t> sizes, torch::Dtype dtype) {
  return torch::from_blob(const_cast<void*>(data), sizes, torch::TensorOptions().dtype(dtype))
      .clone();
}

// Episodes' [T_i, ...] tensors stacked into [E, T, ...], zero past each one's end.
torch::Tensor pad_stack(const std::vector<torch::Tensor>& parts, int64_t steps) {
  std::vector<torch::Tensor> padded;
  for (const auto& p : parts) {
    auto sizes = p.sizes().vec();
    sizes[0] = steps;
    auto out = torch::zeros(sizes, p.options());
    out.slice(0, 0, p.size(0)).copy_(p);
    padded.push_back(out);
  }
  return torch::stack(padded);
}

const char* const kKeys[] = {"inputs", "log_probs", "features", "actions", "unavailable", "reward"};

}  // namespace

void RealEpisodes::begin(int64_t num_envs) {
  const auto& s = shape_;
  inputs_ = torch::zeros({num_envs, s.limit, s.n_agents, s.obs_dim});
  log_probs_ = torch::zeros({num_envs, s.limit, s.n_agents});
  features_ = torch::zeros({num_envs, s.limit, s.feature_dim});
  keep_ = true;
}

void RealEpisodes::record(int64_t step, const torch::Tensor& inputs, const torch::Tensor& log_probs,
                          const torch::Tensor& features) {
  if (step >= shape_.limit) return;
  inputs_.select(1, step).copy_(inputs);
  log_probs_.select(1, step).copy_(log_probs);
  features_.select(1, step).copy_(features);
}

void RealEpisodes::finish(const data::EpisodeBatch& batch) {
  if (!keep_ || batch.n_episodes != inputs_.size(0)) return;
  keep_ = false;
  const auto& s = shape_;
  const int64_t n = s.n_agents, a = s.n_actions, limit = s.limit;
  auto actions = copy_of(batch.actions.data(), {batch.n_episodes, limit, n}, torch::kInt64);
  auto avail = copy_of(batch.avail.data(), {batch.n_episodes, limit + 1, n, a}, torch::kUInt8)
                   .to(torch::kBool);
  auto reward = copy_of(batch.reward.data(), {batch.n_episodes, limit}, torch::kFloat32);
  for (int64_t i = 0; i < batch.n_episodes; ++i) {
    const int64_t t = batch.length[static_cast<size_t>(i)];
    if (t == 0) continue;
    Episode e;
    e.inputs = inputs_[i].slice(0, 0, t).clone();
    e.log_probs = log_probs_[i].slice(0, 0, t).clone();
    e.features = features_[i].slice(0, 0, t).clone();
    e.actions = actions[i].slice(0, 0, t).clone();
    e.unavailable = avail[i].slice(0, 0, t).logical_not();
    e.reward = reward[i].slice(0, 0, t).clone();
    e.terminated = batch.terminated[static_cast<size_t>(i * limit + t - 1)] > 0.5f;
    episodes_.push_back(std::move(e));
  }
}

RealEpisodeBatch RealEpisodes::take() {
  RealEpisodeBatch out;
  if (episodes_.empty()) return out;
  int64_t steps = 0;
  std::vector<torch::Tensor> inputs, log_probs, features, actions, unavailable, reward;
  std::vector<int64_t> last;
  std::vector<float> terminated_at;
  for (const auto& e : episodes_) {
    steps = std::max(steps, e.reward.size(0));
    inputs.push_back(e.inputs);
    log_probs.push_back(e.log_probs);
    features.push_back(e.features);
    actions.push_back(e.actions);
    unavailable.push_back(e.unavailable);
    reward.push_back(e.reward);
    last.push_back(e.reward.size(0) - 1);
    terminated_at.push_back(e.terminated ? 1.0f : 0.0f);
  }
  const auto count = static_cast<int64_t>(episodes_.size());
  out.actor_inputs = pad_stack(inputs, steps);
  out.log_probs = pad_stack(log_probs, steps);
  out.features = pad_stack(features, steps);
  out.actions = pad_stack(actions, steps);
  out.unavailable = pad_stack(unavailable, steps);
  out.reward = pad_stack(reward, steps);
  out.last = torch::tensor(last, torch::kInt64);
  auto step_index = torch::arange(steps, torch::kInt64).unsqueeze(0);
  out.filled = (step_index <= out.last.unsqueeze(1)).to(torch::kFloat32);
  out.terminated = (step_index == out.last.unsqueeze(1)).to(torch::kFloat32) *
                   torch::tensor(terminated_at).view({count, 1});
  episodes_.clear();
  return out;
}

void RealEpisodes::save(torch::serialize::OutputArchive& archive) const {
  std::vector<int64_t> lengths;
  std::vector<float> terminated;
  std::vector<std::vector<torch::Tensor>> parts(std::size(kKeys));
  for (const auto& e : episodes_) {
    lengths.push_back(e.reward.size(0));
    terminated.push_back(e.terminated ? 1.0f : 0.0f);
    const torch::Tensor fields[] = {e.inputs,  e.log_probs,   e.features,
                                    e.actions, e.unavailable, e.reward};
    for (size_t k = 0; k < std::size(kKeys); ++k) parts[k].push_back(fields[k]);
  }
  archive.write("real_pending/lengths", torch::tensor(lengths, torch::kInt64));
  archive.write("real_pending/terminated", torch::tensor(terminated, torch::kFloat32));
  for (size_t k = 0; k < std::size(kKeys); ++k)
    if (!parts[k].empty())
      archive.write(std::string("real_pending/") + kKeys[k], torch::cat(parts[k]));
}

void RealEpisodes::load(torch::serialize::InputArchive& archive) {
  episodes_.clear();
  torch::Tensor lengths, terminated;
  if (!archive.try_read("real_pending/lengths", lengths)) return;
  archive.read("real_pending/terminated", terminated);
  if (lengths.numel() == 0) return;
  std::vector<torch::Tensor> fields(std::size(kKeys));
  for (size_t k = 0; k < std::size(kKeys); ++k)
    archive.read(std::string("real_pending/") + kKeys[k], fields[k]);
  const int64_t steps = lengths.sum().item<int64_t>();
  for (size_t k = 0; k < std::size(kKeys); ++k)
    if (fields[k].dim() == 0 || fields[k].size(0) != steps || terminated.numel() != lengths.numel())
      throw CheckpointError(std::string("real_pending/") + kKeys[k] +
                            ": does not match the pending episodes' lengths");
  int64_t offset = 0;
  for (int64_t i = 0; i < lengths.numel(); ++i) {
    const int64_t t = lengths[i].item<int64_t>();
    Episode e;
    torch::Tensor* targets[] = {&e.inputs,  &e.log_probs,   &e.features,
                                &e.actions, &e.unavailable, &e.reward};
    for (size_t k = 0; k < std::size(kKeys); ++k)
      *targets[k] = fields[k].slice(0, offset, offset + t).clone();
    e.terminated = terminated[i].item<float>() > 0.5f;
    offset += t;
    episodes_.push_back(std::move(e));
  }
}

}  // namespace utopia::algos
