// Running mean and standard deviation of value targets (the MAPPO code's ValueNorm):
// debiased exponential moving averages of the first two moments.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>

namespace utopia::distributed {
class Group;
}

namespace utopia::modules {

struct ValueNormalizerOptions {
  double beta = 0.99999;  // EMA weight of the past
  double epsilon = 1e-5;  // variance floor
};

class ValueNormalizerImpl : public torch::nn::Module {
 public:
  explicit ValueNormalizerImpl(ValueNormalizerOptions options = {});
  // Updates the statistics with a batch of targets (any shape; masked entries are 0 weight).
  // With a group, the batch is the union of its ranks' batches (every rank's statistics
  // stay the same).
  void update(const torch::Tensor& targets, const torch::Tensor& mask,
              distributed::Group* group = nullptr);
  torch::Tensor normalize(const torch::Tensor& x) const;
  torch::Tensor denormalize(const torch::Tensor& x) const;
  double mean() const;
  double stddev() const;

 private:
  ValueNormalizerOptions options_;
  torch::Tensor running_mean_, running_mean_sq_, debiasing_term_;  // buffers: checkpointed
};
TORCH_MODULE(ValueNormalizer);

// PopArt's output-preserving step: after the statistics moved from (old_mean, old_std)
// to (new_mean, new_std), rescales the layer that outputs normalised values so that
// new_std * y' + new_mean == old_std * y + old_mean for every input:
// W' = W old_std / new_std, b' = (old_std b + old_mean - new_mean) / new_std.
void popart_rescale(torch::nn::Linear& layer, double old_mean, double old_std, double new_mean,
                    double new_std);

}  // namespace utopia::modules
