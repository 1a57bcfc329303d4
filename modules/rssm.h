// The recurrent state-space model of the Dreamer family (DreamerV3's RSSM, sized for
// CPUs): a deterministic GRU state h and a stochastic state z, categorical
// (groups x classes one-hots, straight-through gradients, 1% unimix; sampled by
// Gumbel-max on the logits and a scatter, which draws the same distribution as a
// multinomial at a fraction of the cost) or Gaussian.
//   h_t = GRU(h_{t-1}, [z_{t-1}, a_{t-1}]),  prior p(z_t | h_t),  posterior q(z_t | h_t, e_t)
// The model state (features) is [h_t, z_t].
#pragma once

#include <cstdint>

#include <torch/nn/module.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/rnn.h>

#include "modules/batch_noise.h"
#include "modules/mlp.h"

namespace utopia::modules {

struct RssmOptions {
  int64_t embed_dim = 0;   // the observation embedding e_t
  int64_t action_dim = 0;  // the joint action, one-hot per agent
  int64_t deter = 128;     // GRU state (DreamerV3: 512..4096)
  int64_t hidden = 128;    // the MLPs around the GRU
  int64_t groups = 16;     // categorical: groups x classes (DreamerV3: 32 x 32)
  int64_t classes = 16;
  bool gaussian = false;  // a diagonal Gaussian of `gaussian_dim` instead
  int64_t gaussian_dim = 32;
  double unimix = 0.01;  // mixed into the categorical probabilities
};

// Distribution parameters of z: log-probabilities [.., groups, classes] (categorical),
// or mean and std [.., gaussian_dim].
struct LatentStats {
  torch::Tensor a, b;
};

struct RssmSequence {
  torch::Tensor deter;  // [B, T, deter]
  torch::Tensor stoch;  // [B, T, stoch_dim] posterior samples
  LatentStats posterior, prior;
};

struct KlOptions {
  double dynamics_scale = 0.5;        // KL(sg(q) || p): trains the prior
  double representation_scale = 0.1;  // KL(q || sg(p)): trains the posterior
  double free_bits = 1.0;             // nats per step below which a term is not pushed
};

class RssmImpl : public torch::nn::Module {
 public:
  explicit RssmImpl(RssmOptions options);

  int64_t stoch_dim() const;
  int64_t feature_dim() const { return options_.deter + stoch_dim(); }
  const RssmOptions& options() const { return options_; }

  torch::Tensor deter_step(const torch::Tensor& deter, const torch::Tensor& stoch,
                           const torch::Tensor& action);
  LatentStats prior(const torch::Tensor& deter);
  LatentStats posterior(const torch::Tensor& deter, const torch::Tensor& embed);
  // A differentiable sample of z (straight-through for categorical, reparameterised for
  // Gaussian); the batch's rows are the stats' first dimension.
  torch::Tensor sample(const LatentStats& stats, const BatchNoise& batch_noise) const;
  // The same from pre-drawn noise: Gumbel noise (categorical) or N(0, 1) (Gaussian) of the
  // stats' shape; noise(shape) draws it, the batch's rows at `row_dim` of `batch_shape`.
  torch::Tensor sample_with_noise(const LatentStats& stats, const torch::Tensor& noise) const;
  // The most likely z: each group's most probable class one-hot (categorical), the mean
  // (Gaussian). No gradients pass (acting only).
  torch::Tensor mode(const LatentStats& stats) const;
  torch::Tensor noise(std::vector<int64_t> batch_shape, const BatchNoise& batch_noise,
                      int64_t row_dim = 0) const;
  // The posterior pass over sequences: embed [B, T, E], prev_action [B, T, A] (the
  // action before step t; zeros at t = 0), starting from the zero state. The batch's
  // rows are the B sequences.
  RssmSequence observe(const torch::Tensor& embed, const torch::Tensor& prev_action,
                       const BatchNoise& batch_noise);

 private:
  RssmOptions options_;
  torch::nn::Linear input_{nullptr};
  torch::nn::LayerNorm input_norm_{nullptr};
  torch::nn::GRUCell gru_{nullptr};
  Mlp prior_{nullptr}, posterior_{nullptr};
};
TORCH_MODULE(Rssm);

// Stats from a head's raw output (logits, or mean and pre-softplus std).
LatentStats latent_stats(const torch::Tensor& raw, const RssmOptions& options);
// KL(p || q) summed over the latent, per row: [...]
torch::Tensor latent_kl(const LatentStats& p, const LatentStats& q, bool gaussian);
// DreamerV3's loss: dyn * max(free, KL(sg(q) || p)) + rep * max(free, KL(q || sg(p))), per
// row; `kl` (optional) receives the raw KL(q || p).
torch::Tensor kl_loss(const LatentStats& posterior, const LatentStats& prior, bool gaussian,
                      const KlOptions& options, torch::Tensor* kl = nullptr);

}  // namespace utopia::modules
