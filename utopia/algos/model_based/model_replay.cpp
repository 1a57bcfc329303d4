#include "utopia/algos/model_based/model_replay.h"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "utopia/distributed/group.h"

namespace utopia::algos {

ModelReplay::ModelReplay(data::EpisodeShape shape, int64_t capacity, int64_t context_dim,
                         double return_gamma)
    : episodes_(shape, capacity),
      limit_(shape.max_steps),
      context_dim_(context_dim),
      return_gamma_(return_gamma),
      context_cache_(torch::zeros({0, shape.max_steps + 1, context_dim})),
      returns_cache_(torch::zeros({0, shape.max_steps})) {}

std::vector<int64_t> ModelReplay::insert(const data::EpisodeBatch& batch,
                                         const float* acted_context, distributed::Group* group) {
  // One process adds to the running sums step by step (as it always has); ranks add up
  // their batch first and then add the group's total.
  double local[3] = {0, 0, 0};
  double& reward_sum_sq = group ? local[0] : reward_sum_sq_;
  double& return_sum_sq = group ? local[1] : return_sum_sq_;
  double& reward_count = group ? local[2] : reward_count_;
  const std::vector<int64_t> slots = episodes_.insert(batch);
  const int64_t capacity = episodes_.capacity(), rows_needed = episodes_.size();
  if (context_cache_.size(0) < rows_needed) {
    const int64_t grown = std::min(capacity, std::max(rows_needed, 2 * context_cache_.size(0)));
    context_cache_ = torch::cat(
        {context_cache_, torch::zeros({grown - context_cache_.size(0), limit_ + 1, context_dim_})},
        0);
    returns_cache_ =
        torch::cat({returns_cache_, torch::zeros({grown - returns_cache_.size(0), limit_})}, 0);
  }
  for (int64_t i = 0; i < batch.n_episodes; ++i) {
    const int64_t slot = slots[static_cast<size_t>(i)],
                  length = batch.length[static_cast<size_t>(i)];
    if (context_dim_ > 0)
      context_cache_[slot].copy_(
          torch::from_blob(const_cast<float*>(acted_context) + i * (limit_ + 1) * context_dim_,
                           {limit_ + 1, context_dim_}));
    // Discounted returns of the episode; a time-limit cut is the end of the data, not
    // bootstrapped.
    std::vector<float> g(static_cast<size_t>(limit_), 0.0f);
    double running = 0;
    for (int64_t t = length - 1; t >= 0; --t) {
      const double r = batch.reward[static_cast<size_t>(i * limit_ + t)];
      running = r + return_gamma_ * running;
      g[static_cast<size_t>(t)] = static_cast<float>(running);
      reward_sum_sq += r * r;
      return_sum_sq += running * running;
    }
    reward_count += static_cast<double>(length);
    returns_cache_[slot].copy_(torch::tensor(g));
  }
  if (group) {
    std::vector<torch::Tensor> sums = {
        torch::tensor({local[0], local[1], local[2]}, torch::kFloat64)};
    group->allreduce_sum(sums);
    reward_sum_sq_ += sums[0][0].item<double>();
    return_sum_sq_ += sums[0][1].item<double>();
    reward_count_ += sums[0][2].item<double>();
  }
  return slots;
}

std::vector<int64_t> ModelReplay::sample_slots(int64_t count, std::mt19937_64& rng) const {
  if (episodes_.size() <= count) {
    std::vector<int64_t> all(static_cast<size_t>(episodes_.size()));
    for (size_t i = 0; i < all.size(); ++i) all[i] = static_cast<int64_t>(i);
    return all;
  }
  return data::sample_without_replacement(episodes_.size(), count, rng);
}

data::EpisodeTensors ModelReplay::gather(const std::vector<int64_t>& slots) const {
  return episodes_.gather(slots);
}

torch::Tensor ModelReplay::context(const std::vector<int64_t>& slots, int64_t steps) const {
  return context_cache_.index_select(0, torch::tensor(slots, torch::kInt64)).slice(1, 0, steps + 1);
}

torch::Tensor ModelReplay::returns(const std::vector<int64_t>& slots, int64_t steps) const {
  return returns_cache_.index_select(0, torch::tensor(slots, torch::kInt64)).slice(1, 0, steps);
}

void ModelReplay::refresh_context(const std::vector<int64_t>& slots, const torch::Tensor& deter,
                                  const torch::Tensor& valid) {
  if (context_dim_ == 0) return;
  torch::NoGradGuard no_grad;
  const int64_t l = deter.size(1);
  auto index = torch::tensor(slots, torch::kInt64);
  auto cached = context_cache_.index_select(0, index);
  auto v = valid.unsqueeze(2);
  cached.slice(1, 0, l).copy_(v * deter + (1 - v) * cached.slice(1, 0, l));
  context_cache_.index_copy_(0, index, cached);
}

double ModelReplay::reward_scale() const {
  return std::sqrt(reward_sum_sq_ / std::max(1.0, reward_count_)) + 1e-3;
}

double ModelReplay::return_scale() const {
  return std::sqrt(return_sum_sq_ / std::max(1.0, reward_count_)) + 1e-3;
}

void ModelReplay::save(torch::serialize::OutputArchive& archive) const {
  torch::serialize::OutputArchive replay;
  episodes_.save(replay);
  archive.write("replay", replay);
  archive.write("context_cache", context_cache_);
  archive.write("returns_cache", returns_cache_);
  archive.write("reward_sum_sq", torch::tensor(reward_sum_sq_, torch::kFloat64));
  archive.write("return_sum_sq", torch::tensor(return_sum_sq_, torch::kFloat64));
  archive.write("reward_count", torch::tensor(reward_count_, torch::kFloat64));
}

void ModelReplay::load(torch::serialize::InputArchive& archive) {
  torch::serialize::InputArchive replay;
  archive.read("replay", replay);
  episodes_.load(replay);
  archive.read("context_cache", context_cache_);
  archive.read("returns_cache", returns_cache_);
  // A fresh tensor per key: reading into a defined tensor keeps its dtype.
  for (auto [key, field] : {std::pair<const char*, double*>{"reward_sum_sq", &reward_sum_sq_},
                            {"return_sum_sq", &return_sum_sq_},
                            {"reward_count", &reward_count_}}) {
    torch::Tensor value;
    archive.read(key, value);
    *field = value.item<double>();
  }
}

}  // namespace utopia::algos
