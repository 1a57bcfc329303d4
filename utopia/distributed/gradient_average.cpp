#include "utopia/distributed/gradient_average.h"

#include <chrono>
#include <functional>

#include <torch/torch.h>

#include "utopia/distributed/group.h"

namespace utopia::distributed {

void average_gradients(Group* group, const std::vector<torch::Tensor>& parameters, double weight) {
  if (group == nullptr) return;
  torch::NoGradGuard no_grad;
  const auto started = std::chrono::steady_clock::now();
  // Buckets of whole parameters in order; the weight rides in the first bucket's last slot.
  std::vector<std::vector<size_t>> buckets(1);
  int64_t filled = 1;
  for (size_t i = 0; i < parameters.size(); ++i) {
    const int64_t n = parameters[i].numel();
    if (filled > 0 && filled + n > kBucketFloats && !buckets.back().empty()) {
      buckets.emplace_back();
      filled = 0;
    }
    buckets.back().push_back(i);
    filled += n;
  }
  std::vector<torch::Tensor> flat;
  std::vector<std::function<void()>> pending;
  for (size_t b = 0; b < buckets.size(); ++b) {
    std::vector<torch::Tensor> parts;
    for (size_t i : buckets[b]) {
      const torch::Tensor& p = parameters[i];
      parts.push_back(p.grad().defined() ? (p.grad() * weight).flatten()
                                         : torch::zeros({p.numel()}, p.options()));
    }
    if (b == 0) parts.push_back(torch::full({1}, weight, torch::kFloat32));
    flat.push_back(torch::cat(parts));
    pending.push_back(group->start_sum(flat.back()));
  }
  for (auto& wait : pending) wait();
  const float total = flat[0][flat[0].size(0) - 1].item<float>();
  const float scale = total > 0 ? 1.0f / total : 0.0f;
  for (size_t b = 0; b < buckets.size(); ++b) {
    int64_t offset = 0;
    for (size_t i : buckets[b]) {
      torch::Tensor p = parameters[i];
      const int64_t n = p.numel();
      auto mean = flat[b].slice(0, offset, offset + n).view_as(p).mul_(scale);
      if (p.grad().defined())
        p.mutable_grad().copy_(mean);
      else
        p.mutable_grad() = mean.clone();
      offset += n;
    }
  }
  distributed::CollectiveStats& stats = group->gradient_stats();
  stats.calls += static_cast<int64_t>(flat.size());
  for (const auto& f : flat) stats.bytes += static_cast<int64_t>(f.nbytes());
  stats.seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
}

void broadcast_from_first(Group* group, const std::vector<torch::Tensor>& tensors) {
  if (group == nullptr) return;
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> parts;
  for (const auto& t : tensors) parts.push_back(t.detach().flatten().to(torch::kFloat64));
  if (parts.empty()) return;
  std::vector<torch::Tensor> flat = {torch::cat(parts)};
  group->broadcast(flat, 0);
  int64_t offset = 0;
  for (const auto& t : tensors) {
    const int64_t n = t.numel();
    torch::Tensor target = t;
    target.detach().copy_(flat[0].slice(0, offset, offset + n).view(t.sizes()));
    offset += n;
  }
}

}  // namespace utopia::distributed
