#include "utopia/algos/serialize.h"

#include <memory>
#include <sstream>
#include <stdexcept>
#include <utility>
#include <vector>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

namespace utopia::algos {

void write_string(torch::serialize::OutputArchive& archive, const std::string& key,
                  const std::string& value) {
  auto bytes = torch::empty({static_cast<int64_t>(value.size())}, torch::kUInt8);
  std::memcpy(bytes.data_ptr(), value.data(), value.size());
  archive.write(key, bytes);
}

std::string read_string(torch::serialize::InputArchive& archive, const std::string& key) {
  torch::Tensor bytes;
  archive.read(key, bytes);
  bytes = bytes.contiguous();
  return std::string(static_cast<const char*>(bytes.data_ptr()),
                     static_cast<size_t>(bytes.numel()));
}

void write_rng(torch::serialize::OutputArchive& archive, const std::string& key,
               const std::mt19937_64& rng) {
  std::ostringstream out;
  out << rng;
  write_string(archive, key, out.str());
}

void read_rng(torch::serialize::InputArchive& archive, const std::string& key,
              std::mt19937_64& rng) {
  std::istringstream in(read_string(archive, key));
  in >> rng;
}

void write_module(torch::serialize::OutputArchive& archive, const std::string& key,
                  const torch::nn::Module& module) {
  torch::serialize::OutputArchive nested;
  module.save(nested);
  archive.write(key, nested);
}

void read_module(torch::serialize::InputArchive& archive, const std::string& key,
                 torch::nn::Module& module) {
  // LibTorch's load replaces each tensor whole, shape included, without a check: a
  // checkpoint of another width would load and fail later, or not at all.
  const auto shapes = [&module] {
    std::vector<std::pair<std::string, std::vector<int64_t>>> out;
    for (const auto& p : module.named_parameters())
      out.emplace_back(p.key(), p.value().sizes().vec());
    for (const auto& b : module.named_buffers()) out.emplace_back(b.key(), b.value().sizes().vec());
    return out;
  };
  const auto built = shapes();
  torch::serialize::InputArchive nested;
  archive.read(key, nested);
  module.load(nested);
  const auto loaded = shapes();
  if (loaded.size() != built.size())
    throw std::runtime_error(fmt::format("{} has {} tensors in the checkpoint, {} here", key,
                                         loaded.size(), built.size()));
  for (size_t i = 0; i < built.size(); ++i)
    if (loaded[i] != built[i])
      throw std::runtime_error(fmt::format("{}.{} has shape [{}] in the checkpoint, [{}] here", key,
                                           built[i].first, fmt::join(loaded[i].second, ", "),
                                           fmt::join(built[i].second, ", ")));
}

void write_optimizer(torch::serialize::OutputArchive& archive, const std::string& key,
                     const torch::optim::Optimizer& optimizer) {
  torch::serialize::OutputArchive nested;
  optimizer.save(nested);
  archive.write(key, nested);
}

void read_optimizer(torch::serialize::InputArchive& archive, const std::string& key,
                    torch::optim::Optimizer& optimizer) {
  std::vector<std::unique_ptr<torch::optim::OptimizerOptions>> options;
  for (const auto& group : optimizer.param_groups()) options.push_back(group.options().clone());
  torch::serialize::InputArchive nested;
  archive.read(key, nested);
  optimizer.load(nested);
  auto& groups = optimizer.param_groups();
  if (groups.size() != options.size())
    throw std::runtime_error(
        fmt::format("optimizer \"{}\" has {} parameter groups in the checkpoint, {} here", key,
                    groups.size(), options.size()));
  for (size_t i = 0; i < groups.size(); ++i) groups[i].set_options(std::move(options[i]));
}

void blend_parameters(const torch::nn::Module& src, torch::nn::Module& dst, double tau) {
  torch::NoGradGuard no_grad;
  auto from = src.parameters();
  auto to = dst.parameters();
  for (size_t i = 0; i < from.size(); ++i) {
    if (tau >= 1.0)
      to[i].copy_(from[i]);
    else
      to[i].mul_(1.0 - tau).add_(from[i], tau);
  }
}

void append_parameters(const torch::nn::Module& module, std::vector<float>& out) {
  for (const auto& p : module.parameters()) {
    auto flat = p.detach().contiguous().view(-1);
    const float* data = flat.data_ptr<float>();
    out.insert(out.end(), data, data + flat.numel());
  }
}

}  // namespace utopia::algos
