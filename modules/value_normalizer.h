// Running mean and standard deviation of value targets (the MAPPO code's ValueNorm):
// debiased exponential moving averages of the first two moments.
#pragma once

#include <torch/nn/module.h>

namespace utopia::modules {

struct ValueNormalizerOptions {
  double beta = 0.99999;  // EMA weight of the past
  double epsilon = 1e-5;  // variance floor
};

class ValueNormalizerImpl : public torch::nn::Module {
 public:
  explicit ValueNormalizerImpl(ValueNormalizerOptions options = {});
  // Updates the statistics with a batch of targets (any shape; masked entries are 0 weight).
  void update(const torch::Tensor& targets, const torch::Tensor& mask);
  torch::Tensor normalize(const torch::Tensor& x) const;
  torch::Tensor denormalize(const torch::Tensor& x) const;
  double mean() const;
  double stddev() const;

 private:
  ValueNormalizerOptions options_;
  torch::Tensor running_mean_, running_mean_sq_, debiasing_term_;  // buffers: checkpointed
};
TORCH_MODULE(ValueNormalizer);

}  // namespace utopia::modules
