#include "modules/batch_noise.h"

#include <stdexcept>

#include <torch/torch.h>

namespace utopia::modules {

RowLayout RowLayout::span(int64_t offset, int64_t count, int64_t global_rows) {
  RowLayout l;
  l.global_rows = global_rows;
  l.rows = torch::arange(offset, offset + count, torch::kInt64);
  return l;
}

RowLayout RowLayout::per_row(int64_t n) const {
  if (whole()) return *this;
  RowLayout l;
  l.global_rows = global_rows * n;
  l.rows = (rows.unsqueeze(1) * n + torch::arange(n, torch::kInt64).unsqueeze(0)).flatten();
  return l;
}

PickedRows pick_rows(const torch::Tensor& picked, const RowLayout& from) {
  if (from.whole()) return {picked, RowLayout{}};
  auto local_of_global = torch::full({from.global_rows}, int64_t{-1}, torch::kInt64);
  local_of_global.index_copy_(0, from.rows, torch::arange(from.rows.size(0), torch::kInt64));
  auto local = local_of_global.index_select(0, picked);
  auto positions = (local >= 0).nonzero().squeeze(1);
  PickedRows out;
  out.local = local.index_select(0, positions);
  out.layout.global_rows = picked.size(0);
  out.layout.rows = positions;
  return out;
}

BatchNoise::BatchNoise(at::Generator& generator) : generator_(&generator) {}

BatchNoise::BatchNoise(at::Generator& generator, RowLayout layout)
    : generator_(&generator), layout_(std::move(layout)) {}

std::vector<int64_t> BatchNoise::global_shape(std::vector<int64_t> shape, int64_t row_dim) const {
  if (layout_.whole()) return shape;
  if (shape.at(static_cast<size_t>(row_dim)) != layout_.rows.size(0))
    throw std::logic_error("BatchNoise: the draw's row count is not this process's");
  shape[static_cast<size_t>(row_dim)] = layout_.global_rows;
  return shape;
}

torch::Tensor BatchNoise::mine(const torch::Tensor& global, int64_t row_dim) const {
  return layout_.whole() ? global : global.index_select(row_dim, layout_.rows);
}

BatchNoise BatchNoise::per_row(int64_t n) const {
  if (is_none()) return none();
  return {*generator_, layout_.per_row(n)};
}

torch::Tensor BatchNoise::rand(std::vector<int64_t> shape, int64_t row_dim) const {
  if (is_none()) throw std::logic_error("BatchNoise::none(): no noise-free uniform draw");
  return mine(torch::rand(global_shape(std::move(shape), row_dim), *generator_), row_dim);
}

torch::Tensor BatchNoise::randn(std::vector<int64_t> shape, int64_t row_dim) const {
  if (is_none()) return torch::zeros(shape);
  return mine(torch::randn(global_shape(std::move(shape), row_dim), *generator_), row_dim);
}

torch::Tensor BatchNoise::randint(int64_t low, int64_t high, std::vector<int64_t> shape,
                                  int64_t row_dim) const {
  if (is_none()) throw std::logic_error("BatchNoise::none(): no noise-free integer draw");
  return mine(torch::randint(low, high, global_shape(std::move(shape), row_dim), *generator_,
                             torch::kInt64),
              row_dim);
}

}  // namespace utopia::modules
