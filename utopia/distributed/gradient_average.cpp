#include "utopia/distributed/gradient_average.h"

#include <chrono>

#include <torch/torch.h>

#include "utopia/distributed/group.h"

namespace utopia::distributed {

void average_gradients(Group* group, const std::vector<GradientShare>& shares) {
  if (group == nullptr) return;
  torch::NoGradGuard no_grad;
  const auto started = std::chrono::steady_clock::now();
  struct Entry {
    torch::Tensor parameter;
    size_t share;
  };
  std::vector<Entry> entries;
  for (size_t k = 0; k < shares.size(); ++k)
    for (const auto& p : shares[k].parameters) entries.push_back({p, k});
  // Buckets of whole parameters in order; the shares' weights ride at the first one's end.
  const int64_t n_weights = static_cast<int64_t>(shares.size());
  std::vector<std::vector<size_t>> buckets(1);
  int64_t filled = n_weights;
  for (size_t i = 0; i < entries.size(); ++i) {
    const int64_t n = entries[i].parameter.numel();
    if (filled + n > kBucketFloats && !buckets.back().empty()) {
      buckets.emplace_back();
      filled = 0;
    }
    buckets.back().push_back(i);
    filled += n;
  }
  std::vector<torch::Tensor> flat;
  for (size_t b = 0; b < buckets.size(); ++b) {
    std::vector<torch::Tensor> parts;
    for (size_t i : buckets[b]) {
      const torch::Tensor& p = entries[i].parameter;
      const double weight = shares[entries[i].share].weight;
      parts.push_back(p.grad().defined() ? (p.grad() * weight).flatten()
                                         : torch::zeros({p.numel()}, p.options()));
    }
    if (b == 0)
      for (const auto& share : shares)
        parts.push_back(torch::full({1}, share.weight, torch::kFloat32));
    flat.push_back(torch::cat(parts));
  }
  group->allreduce_sum(flat);
  std::vector<float> scale;
  const torch::Tensor totals = flat[0].slice(0, flat[0].size(0) - n_weights);
  for (int64_t k = 0; k < n_weights; ++k) {
    const float total = totals[k].item<float>();
    scale.push_back(total > 0 ? 1.0f / total : 0.0f);
  }
  for (size_t b = 0; b < buckets.size(); ++b) {
    int64_t offset = 0;
    for (size_t i : buckets[b]) {
      torch::Tensor p = entries[i].parameter;
      const int64_t n = p.numel();
      auto mean = flat[b].slice(0, offset, offset + n).view_as(p).mul_(scale[entries[i].share]);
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
  stats.seconds +=
      std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
}

void average_gradients(Group* group, const std::vector<torch::Tensor>& parameters, double weight) {
  average_gradients(group, std::vector<GradientShare>{{parameters, weight}});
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
