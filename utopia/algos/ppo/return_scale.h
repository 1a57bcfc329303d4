// DreamerV3's return normalisation (Hafner et al. 2023, "Robust predictions"): advantages
// are divided by max(1, S), S an exponential moving average of the spread between the 95th
// and the 5th percentile of the batch's returns. Unlike a per-batch standardisation it
// does not scale advantages up when the returns carry no signal: with sparse or absent
// rewards the critic's noise stays below a unit step instead of becoming one.
#pragma once

#include <torch/types.h>

namespace utopia::distributed {
class Group;
}

namespace utopia::algos {

struct ReturnScaleOptions {
  double decay = 0.99;             // EMA weight of the past
  double low = 0.05, high = 0.95;  // the percentiles whose spread is S
};

// The spread quantile(high) - quantile(low) of x's elements where mask is 1 (0 when none
// is). With a group, the mean of the ranks' spreads (every rank gets the same number).
double masked_percentile_range(const torch::Tensor& x, const torch::Tensor& mask, double low,
                               double high, distributed::Group* group = nullptr);

class ReturnScale {
 public:
  explicit ReturnScale(ReturnScaleOptions options = {}) : options_(options) {}
  // Moves S towards the batch's spread (the first batch sets it).
  void update(const torch::Tensor& returns, const torch::Tensor& mask,
              distributed::Group* group = nullptr);
  // max(1, S); 1 before the first update.
  double divisor() const;
  // S, < 0 before the first update (the checkpointed state).
  double range() const { return range_; }
  void set_range(double range) { range_ = range; }

 private:
  ReturnScaleOptions options_;
  double range_ = -1;
};

}  // namespace utopia::algos
