// Random draws for the rows of a batch that may be one process's part of a larger one.
//
// Data parallel: a rank holds some rows of the global batch. Each draw is made for the
// whole global batch from a generator every rank holds in the same state, and the rank
// keeps its own rows, so a row's noise does not depend on how the batch is split and
// the generators stay in step. In one process the draw is the plain draw.
#pragma once

#include <cstdint>
#include <vector>

#include <ATen/core/Generator.h>
#include <torch/types.h>

namespace utopia::modules {

// Where a process's rows sit in the global batch.
struct RowLayout {
  int64_t global_rows = -1;  // -1: this process holds the whole batch
  torch::Tensor rows;        // [local rows] int64 positions in the global batch, in order

  bool whole() const { return global_rows < 0; }
  // The global batch's rows, given this process's count.
  int64_t total(int64_t local_rows) const { return whole() ? local_rows : global_rows; }
  // Rows [offset, offset + count) of `global_rows`.
  static RowLayout span(int64_t offset, int64_t count, int64_t global_rows);
  // Each row as `n` consecutive rows (a row of N agents as N agent rows).
  RowLayout per_row(int64_t n) const;
};

// The entries of `picked` (positions in the global batch laid out as `from`) that are
// this process's rows: their local indices, and their positions in `picked` as the
// layout of the batch they form.
struct PickedRows {
  torch::Tensor local;
  RowLayout layout;
};
PickedRows pick_rows(const torch::Tensor& picked, const RowLayout& from);

class BatchNoise {
 public:
  // The whole batch is here: draws are the generator's plain draws.
  BatchNoise(at::Generator& generator);  // NOLINT(google-explicit-constructor)
  BatchNoise(at::Generator& generator, RowLayout layout);
  // No noise: randn() draws zeros (a sampler's mean path), rand() and randint() throw, as
  // no uniform draw has a noise-free value.
  static BatchNoise none() { return BatchNoise(); }
  bool is_none() const { return generator_ == nullptr; }

  // `shape[row_dim]` is this process's row count.
  torch::Tensor rand(std::vector<int64_t> shape, int64_t row_dim = 0) const;
  torch::Tensor randn(std::vector<int64_t> shape, int64_t row_dim = 0) const;
  torch::Tensor randint(int64_t low, int64_t high, std::vector<int64_t> shape,
                        int64_t row_dim = 0) const;

  BatchNoise per_row(int64_t n) const;

 private:
  BatchNoise() = default;
  std::vector<int64_t> global_shape(std::vector<int64_t> shape, int64_t row_dim) const;
  torch::Tensor mine(const torch::Tensor& global, int64_t row_dim) const;

  at::Generator* generator_ = nullptr;
  RowLayout layout_;
};

}  // namespace utopia::modules
