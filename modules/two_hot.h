// Symlog two-hot regression (DreamerV3): a scalar y is encoded in symlog space as
// weights on its two neighbouring bins of a fixed grid; a head predicts logits over
// the bins, trained by cross-entropy, and decodes to symexp(sum softmax * bins).
#pragma once

#include <cstdint>

#include <torch/types.h>

namespace utopia::modules {

torch::Tensor symlog(const torch::Tensor& x);
torch::Tensor symexp(const torch::Tensor& x);

class TwoHot {
 public:
  // DreamerV3: 255 bins over [-20, 20] in symlog space.
  explicit TwoHot(int64_t bins = 255, double low = -20.0, double high = 20.0);
  int64_t bins() const { return bins_; }
  // y [...] -> targets [..., bins]; each row has weight on at most two adjacent bins.
  torch::Tensor encode(const torch::Tensor& y) const;
  // logits [..., bins] -> y [...]
  torch::Tensor decode(const torch::Tensor& logits) const;
  // Cross-entropy of logits against encode(y): [...]
  torch::Tensor loss(const torch::Tensor& logits, const torch::Tensor& y) const;

 private:
  int64_t bins_;
  double low_, high_;
  torch::Tensor grid_;  // [bins] in symlog space
};

}  // namespace utopia::modules
