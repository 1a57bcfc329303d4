#include "utopia/data/episode_buffer.h"

#include <algorithm>
#include <numeric>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include "utopia/core/errors.h"

namespace utopia::data {

namespace {

torch::Tensor from_vector(const void* data, std::vector<int64_t> sizes, torch::Dtype dtype) {
  return torch::from_blob(const_cast<void*>(data), sizes, torch::TensorOptions().dtype(dtype))
      .clone();
}

}  // namespace

EpisodeBuffer::EpisodeBuffer(EpisodeShape s, int64_t capacity) : shape_(s), capacity_(capacity) {
  reserve(1);
}

void EpisodeBuffer::reserve(int64_t episodes) {
  // Storage grows geometrically up to the capacity: a large buffer on a large map costs
  // memory only as it fills.
  const int64_t allocated = obs_.defined() ? obs_.size(0) : 0;
  if (episodes <= allocated) return;
  const int64_t c = std::min(capacity_, std::max({episodes, 2 * allocated, int64_t{64}}));
  const int64_t t = shape_.max_steps, n = shape_.n_agents;
  auto grow = [&](torch::Tensor& x, torch::Tensor fresh) {
    if (x.defined()) fresh.slice(0, 0, allocated).copy_(x);
    x = std::move(fresh);
  };
  grow(obs_, torch::zeros({c, t + 1, n, shape_.obs_dim}));
  grow(state_, torch::zeros({c, t + 1, shape_.state_dim}));
  grow(avail_, torch::zeros({c, t + 1, n, shape_.n_actions}, torch::kBool));
  grow(actions_, torch::zeros({c, t, n}, torch::kInt64));
  grow(reward_, torch::zeros({c, t}));
  grow(terminated_, torch::zeros({c, t}));
  grow(filled_, torch::zeros({c, t}));
  grow(length_, torch::zeros({c}, torch::kInt64));
}

std::vector<int64_t> EpisodeBuffer::insert(const EpisodeBatch& b) {
  const int64_t e = b.n_episodes, t = shape_.max_steps, n = shape_.n_agents;
  auto obs = from_vector(b.obs.data(), {e, t + 1, n, shape_.obs_dim}, torch::kFloat32);
  auto state = from_vector(b.state.data(), {e, t + 1, shape_.state_dim}, torch::kFloat32);
  auto avail =
      from_vector(b.avail.data(), {e, t + 1, n, shape_.n_actions}, torch::kUInt8).to(torch::kBool);
  auto actions = from_vector(b.actions.data(), {e, t, n}, torch::kInt64);
  auto reward = from_vector(b.reward.data(), {e, t}, torch::kFloat32);
  auto terminated = from_vector(b.terminated.data(), {e, t}, torch::kFloat32);
  auto filled = from_vector(b.filled.data(), {e, t}, torch::kFloat32);
  auto length = from_vector(b.length.data(), {e}, torch::kInt64);
  reserve(std::min(capacity_, size_ + e));
  // Slots in ring order; one index_copy_ per tensor.
  std::vector<int64_t> slots(static_cast<size_t>(e));
  for (int64_t i = 0; i < e; ++i) slots[static_cast<size_t>(i)] = (next_ + i) % capacity_;
  auto index = torch::tensor(slots, torch::kInt64);
  obs_.index_copy_(0, index, obs);
  state_.index_copy_(0, index, state);
  avail_.index_copy_(0, index, avail);
  actions_.index_copy_(0, index, actions);
  reward_.index_copy_(0, index, reward);
  terminated_.index_copy_(0, index, terminated);
  filled_.index_copy_(0, index, filled);
  length_.index_copy_(0, index, length);
  next_ = (next_ + e) % capacity_;
  size_ = std::min(capacity_, size_ + e);
  return slots;
}

std::vector<int64_t> sample_without_replacement(int64_t n, int64_t count, std::mt19937_64& rng) {
  std::vector<int64_t> values(static_cast<size_t>(n));
  std::iota(values.begin(), values.end(), 0);
  for (int64_t i = 0; i < count; ++i) {
    std::uniform_int_distribution<int64_t> pick(i, n - 1);
    std::swap(values[static_cast<size_t>(i)], values[static_cast<size_t>(pick(rng))]);
  }
  values.resize(static_cast<size_t>(count));
  return values;
}

EpisodeTensors EpisodeBuffer::sample(int64_t batch_size, std::mt19937_64& rng) const {
  return gather(sample_without_replacement(size_, batch_size, rng));  // of the filled slots
}

EpisodeTensors EpisodeBuffer::gather(const std::vector<int64_t>& slots) const {
  auto index = torch::tensor(slots, torch::kInt64);
  int64_t t = length_.index_select(0, index).max().item<int64_t>();
  EpisodeTensors out;
  out.obs = obs_.index_select(0, index).slice(1, 0, t + 1);
  out.state = state_.index_select(0, index).slice(1, 0, t + 1);
  out.avail = avail_.index_select(0, index).slice(1, 0, t + 1);
  out.actions = actions_.index_select(0, index).slice(1, 0, t);
  out.reward = reward_.index_select(0, index).slice(1, 0, t);
  out.terminated = terminated_.index_select(0, index).slice(1, 0, t);
  out.filled = filled_.index_select(0, index).slice(1, 0, t);
  return out;
}

namespace {

// Flat row indices (slot * rows_per_slot + t) of the rows t < length + extra.
torch::Tensor used_rows(const torch::Tensor& length, int64_t rows_per_slot, int64_t extra) {
  auto t = torch::arange(rows_per_slot, torch::kInt64).unsqueeze(0);
  return (t < (length + extra).unsqueeze(1)).flatten().nonzero().squeeze(1);
}

// [slots, rows, ...] -> [slots * rows, ...] (a view: the slots are contiguous).
torch::Tensor rows_view(const torch::Tensor& x, int64_t slots) {
  auto sizes = x.sizes().vec();
  sizes.erase(sizes.begin());
  sizes[0] = slots * x.size(1);  // explicit, not -1: an empty buffer has no elements
  return x.slice(0, 0, slots).view(sizes);
}

}  // namespace

std::vector<EpisodeBuffer::Field> EpisodeBuffer::fields() const {
  return {{"obs", obs_, true},        {"state", state_, true},
          {"avail", avail_, true},    {"actions", actions_, false},
          {"reward", reward_, false}, {"terminated", terminated_, false},
          {"filled", filled_, false}};
}

void EpisodeBuffer::save(torch::serialize::OutputArchive& archive) const {
  archive.write("size", torch::tensor(size_));
  archive.write("next", torch::tensor(next_));
  archive.write("packed", torch::tensor(int64_t{1}));
  auto length = length_.slice(0, 0, size_);
  archive.write("length", length);
  const int64_t t = shape_.max_steps;
  auto observation_rows = used_rows(length, t + 1, 1), step_rows = used_rows(length, t, 0);
  for (const Field& f : fields())
    archive.write(f.key, rows_view(f.tensor, size_)
                             .index_select(0, f.per_observation ? observation_rows : step_rows));
}

void EpisodeBuffer::load(torch::serialize::InputArchive& archive) {
  torch::Tensor size, next, packed;
  archive.read("size", size);
  archive.read("next", next);
  size_ = size.item<int64_t>();
  next_ = next.item<int64_t>();
  if (size_ < 0 || size_ > capacity_ || next_ < 0 || next_ >= std::max<int64_t>(capacity_, 1))
    throw CheckpointError(fmt::format(
        "the checkpoint's replay buffer holds {} episodes, more than this run's capacity of {}.",
        size_, capacity_));
  reserve(size_);
  auto misfit = [&](const char* key, const torch::Tensor& src) {
    return CheckpointError(fmt::format(
        "the checkpoint's replay buffer field \"{}\" has shape {}, which does not fit this run.",
        key, fmt::join(src.sizes(), "x")));
  };
  const bool whole_slots = !archive.try_read("packed", packed);  // earlier builds
  torch::Tensor length;
  archive.read("length", length);
  const int64_t t = shape_.max_steps;
  if (length.dim() != 1 || length.size(0) != size_ || length.scalar_type() != torch::kInt64 ||
      (size_ > 0 && (length.min().item<int64_t>() < 0 || length.max().item<int64_t>() > t)))
    throw misfit("length", length);
  length_.slice(0, 0, size_).copy_(length);
  auto observation_rows = used_rows(length, t + 1, 1), step_rows = used_rows(length, t, 0);
  for (const Field& f : fields()) {
    torch::Tensor src;
    archive.read(f.key, src);
    if (whole_slots) {
      auto slots = f.tensor.slice(0, 0, size_);
      if (src.sizes() != slots.sizes()) throw misfit(f.key, src);
      slots.copy_(src);
      continue;
    }
    const auto& rows = f.per_observation ? observation_rows : step_rows;
    auto view = rows_view(f.tensor, size_);
    if (src.dim() != view.dim() || src.size(0) != rows.size(0) ||
        src.sizes().slice(1) != view.sizes().slice(1) || src.scalar_type() != view.scalar_type())
      throw misfit(f.key, src);
    view.zero_();
    view.index_copy_(0, rows, src);
  }
}

}  // namespace utopia::data
