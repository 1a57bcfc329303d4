#include "utopia/algos/weight_average.h"

#include <algorithm>
#include <stdexcept>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

namespace utopia::algos {

WeightAverage::WeightAverage(const std::vector<torch::nn::Module*>& modules) {
  torch::NoGradGuard no_grad;
  for (const torch::nn::Module* module : modules)
    for (const auto& p : module->parameters()) {
      parameters_.push_back(p);
      average_.push_back(p.detach().clone());
    }
}

void WeightAverage::update(double decay) {
  if (!swapped_.empty()) throw std::logic_error("WeightAverage::update inside a Scope");
  torch::NoGradGuard no_grad;
  for (size_t i = 0; i < parameters_.size(); ++i) {
    if (updates_ == 0)
      average_[i].copy_(parameters_[i]);
    else
      average_[i].mul_(decay).add_(parameters_[i], 1.0 - decay);
  }
  ++updates_;
}

void WeightAverage::swap(const std::vector<size_t>& indices) {
  for (const size_t i : indices) {
    torch::Tensor live = parameters_[i].data();
    parameters_[i].set_data(average_[i]);
    average_[i] = live;
  }
}

std::vector<size_t> WeightAverage::indices_of(
    const std::vector<torch::nn::Module*>& modules) const {
  std::vector<size_t> indices;
  for (const torch::nn::Module* module : modules)
    for (const auto& p : module->parameters()) {
      size_t i = 0;
      while (i < parameters_.size() && !parameters_[i].is_same(p)) ++i;
      if (i == parameters_.size())
        throw std::logic_error(
            fmt::format("WeightAverage::Scope: a parameter of {} is not averaged", module->name()));
      indices.push_back(i);
    }
  // A module given with one of its submodules lists their shared tensors twice; swapping
  // one twice would give it back its live weights.
  std::sort(indices.begin(), indices.end());
  indices.erase(std::unique(indices.begin(), indices.end()), indices.end());
  return indices;
}

WeightAverage::Scope::Scope(WeightAverage& average) : average_(average) {
  if (!average_.swapped_.empty()) throw std::logic_error("WeightAverage::Scope nested");
  std::vector<size_t> all(average_.parameters_.size());
  for (size_t i = 0; i < all.size(); ++i) all[i] = i;
  average_.swap(all);
  average_.swapped_ = std::move(all);
}

WeightAverage::Scope::Scope(WeightAverage& average, const std::vector<torch::nn::Module*>& only)
    : average_(average) {
  if (!average_.swapped_.empty()) throw std::logic_error("WeightAverage::Scope nested");
  std::vector<size_t> indices = average_.indices_of(only);
  if (indices.empty()) throw std::logic_error("WeightAverage::Scope: no parameters to swap");
  average_.swap(indices);
  average_.swapped_ = std::move(indices);
}

WeightAverage::Scope::~Scope() {
  average_.swap(average_.swapped_);
  average_.swapped_.clear();
}

void WeightAverage::save(torch::serialize::OutputArchive& archive, const std::string& key) const {
  if (!swapped_.empty()) throw std::logic_error("WeightAverage::save inside a Scope");
  torch::serialize::OutputArchive nested;
  nested.write("updates", torch::tensor(updates_, torch::kInt64));
  for (size_t i = 0; i < average_.size(); ++i) nested.write(std::to_string(i), average_[i]);
  archive.write(key, nested);
}

bool WeightAverage::load(torch::serialize::InputArchive& archive, const std::string& key) {
  if (!swapped_.empty()) throw std::logic_error("WeightAverage::load inside a Scope");
  torch::serialize::InputArchive nested;
  if (!archive.try_read(key, nested)) {
    torch::NoGradGuard no_grad;
    for (size_t i = 0; i < parameters_.size(); ++i) average_[i].copy_(parameters_[i]);
    updates_ = 0;
    return false;
  }
  torch::Tensor updates;
  nested.read("updates", updates);
  for (size_t i = 0; i < average_.size(); ++i) {
    torch::Tensor value;  // a fresh tensor: reading into a defined one keeps its dtype
    nested.read(std::to_string(i), value);
    if (!value.sizes().equals(average_[i].sizes()) || value.dtype() != average_[i].dtype())
      throw std::runtime_error(
          fmt::format("the checkpoint's {} tensor {} has shape {}, the parameter {}", key, i,
                      fmt::join(value.sizes(), "x"), fmt::join(average_[i].sizes(), "x")));
    average_[i] = value;
  }
  updates_ = updates.item<int64_t>();
  return true;
}

}  // namespace utopia::algos
