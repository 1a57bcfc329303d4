// What counts as noise in an observation (the guided model of UTOPIA): a learned
// soft split of every observation feature f, per agent type, into weights
// w_x + w_y + w_z = 1 (x relevant, y transition-irrelevant, z reward-irrelevant), and
// the predictors that train it. On normalised features (mean 0):
//   x = w_x o,  y = w_y o,  z = w_z o.
// Predictors, trained for accuracy on full observations against targets that do not
// depend on the split: T(o_i, a, id) -> o_i' (next normalised obs), R(o_1..o_n, a) -> r,
// V(o_1..o_n) -> G (discounted return).
// Split loss (gradient to the split only; the predictors act as fixed critics), in one
// of two tests (SplitTest):
//  divergence, the design's: the predictors' change when a part is dropped,
//   || T((w_x+w_z) o, a) - T(o, a) ||^2                    y does not move the transition
//   + || R((w_x+w_y) o, a) - R(o, a) ||^2 + || V((w_x+w_y) o) - V(o) ||^2   z: no reward
//  held_out: the predictors' error against the real targets, on episodes they are not
//   trained on, when a part is dropped,
//   || T((w_x+w_z) o, a) - o' ||^2 + || R((w_x+w_y) o, a) - r ||^2 + || V((w_x+w_y) o) - G ||^2.
//   A predictor that has fitted a distractor to its own training episodes does worse on
//   the others with it than without it, so the split drops what the divergence test keeps.
//  Both add the bottleneck beta * sum_f w_x[f].
// Purity: log p(O=1 | x) = -sum_f (w_y[f] + w_z[f]) x_f^2, gradient -2 (w_y + w_z) x.
#pragma once

#include <cstdint>
#include <vector>

#include <torch/nn/module.h>

#include "modules/mlp.h"

namespace utopia::modules {

enum class SplitTest {
  divergence,  // against the predictors' own full-observation outputs
  held_out,    // against the real targets, on rows the predictors are not trained on
};

// How the split's tests drop a part of the observation.
enum class SplitDrop {
  // Scaled: the test's input is (w_x + w_z) o or (w_x + w_y) o (the design's). A feature
  // shrunk by half often predicts as well as a whole one, so the bottleneck can push a
  // needed feature out of x a little at a time.
  scale,
  // Sampled: each feature is kept whole or dropped to its mean, with the weight as the
  // probability of keeping it, through a relaxed Bernoulli gate (binary concrete,
  // temperature gate_temperature) so the split still gets a gradient. The test then prices
  // what removing a feature costs.
  sample,
};

// What the predictors T, R and V train on.
enum class PredictorDrop {
  none,  // the full observations (the design's)
  // The split's own drops, sampled hard: T on observations with each feature kept with
  // probability w_x + w_z (as the y test keeps it), R and V with w_x + w_y (the z test's),
  // one draw per row and feature for all agents, the weights held fixed. A predictor
  // trained only on whole observations reads a distractor it has fitted even where it
  // carries nothing, so dropping it costs the test something; trained on the drops, it
  // learns to do without what it can, and the test prices only what it cannot.
  split,
};

struct GuidanceModelOptions {
  int64_t n_agents = 0;
  int64_t obs_dim = 0;
  int64_t n_actions = 0;
  std::vector<int64_t> agent_type;  // per agent, 0..types-1 (empty: one type per agent id)
  int64_t hidden = 128;
  double beta = 1e-2;  // bottleneck weight on sum_f w_x[f]
  double initial_x_logit =
      2.0;  // w_x starts at e^2 / (e^2 + 2) = 0.79: little purification untrained
  SplitTest split_test = SplitTest::divergence;
  SplitDrop split_drop = SplitDrop::scale;
  double gate_temperature = 0.5;  // SplitDrop::sample
  PredictorDrop predictor_drop = PredictorDrop::none;
  // The sampled drops (SplitDrop::sample, PredictorDrop::split) keep a feature with
  // probability (1 - drop_floor) times its weight: each is dropped at least this often, so
  // a feature at w near 1 is still tested (its gate's gradient does not vanish) and the
  // predictors still learn to do without it.
  double drop_floor = 0.0;
  // PredictorDrop::split drops a feature from the predictors' inputs with this fraction of
  // the split's drop probability: T keeps it with 1 - q (1 - (1 - drop_floor)(w_x + w_z)),
  // R and V likewise with w_x + w_y. Below 1, the predictors still learn to do without a
  // distractor, but lean less on one of two features that duplicate each other.
  double predictor_drop_fraction = 1.0;
  // Per feature, the split decision it shares (0..ties-1, every index used): one logit
  // triple per tie, so features that describe one entity go to x, y or z together. Empty:
  // every feature decides alone (the design's).
  std::vector<int64_t> feature_tie;
};

// One batch of transitions for the guidance model, all features normalised.
struct GuidanceBatch {
  torch::Tensor obs;           // [B, N, O]
  torch::Tensor joint_action;  // [B, N * A] one-hot per agent
  torch::Tensor next_obs;      // [B, N, O]
  torch::Tensor reward;        // [B] normalised
  torch::Tensor value_target;  // [B] normalised discounted return
  torch::Tensor mask;          // [B] 1 for real steps
  // [B] 1 for the rows of the episodes the split is tested on and the predictors are
  // not trained on (SplitTest::held_out; unused by the divergence test).
  torch::Tensor held_out;
  // [B, N, O] 1 keep, 0 drop to the mean: random contexts for the reward and value tests
  // (GuidanceConfig::context_dropout). The predictors R and V train on obs * predictor_keep;
  // the split's z test drops its z parts from obs * split_keep, so a task feature that
  // another one duplicates still counts in the rows where the other is missing. Undefined:
  // every feature is kept.
  torch::Tensor predictor_keep, split_keep;
  // [B, N or 1, O, 2] uniform draws in (0, 1) for the y and z tests' gates
  // (SplitDrop::sample); with 1, every agent's feature f shares its row's draw.
  torch::Tensor split_noise;
  // [B, 1, O, 2] uniform draws in (0, 1) for the predictors' drops (PredictorDrop::split):
  // T's, then R's and V's.
  torch::Tensor predictor_noise;
};

// The predictors' mean squared errors against the real targets (T's summed over the
// next observation's features, as the split's y test sums them).
struct PredictorErrors {
  double transition = 0, reward = 0, value = 0;
  double rows = 0;  // the rows averaged over
};

struct GuidanceLosses {
  torch::Tensor predictors;  // trains T, R, V
  torch::Tensor split;       // trains the split logits only
  double transition = 0, reward = 0, value = 0, bottleneck = 0;
  // The rows each loss averaged over (the held-out test splits the batch in two), the
  // weights of the two gradients when they are averaged over ranks.
  double predictor_rows = 0, split_rows = 0;
};

class GuidanceModelImpl : public torch::nn::Module {
 public:
  explicit GuidanceModelImpl(GuidanceModelOptions options);

  // [N, O, 3]: (w_x, w_y, w_z) per agent and feature.
  torch::Tensor agent_weights() const;
  // [N, O]: w_y + w_z, the weight of a feature's deviation in the purity.
  torch::Tensor noise_weight() const;
  GuidanceLosses losses(const GuidanceBatch& batch);
  // The split's test with a chosen part dropped: the predictors' errors when every
  // observation is multiplied by `keep` ([O], [N, O] or [B, N, O]; 1 keeps a feature, 0
  // drops it to its mean), on the rows the split is tested on (the held-out episodes under
  // SplitTest::held_out, else every real row). Dropping a whole group of features at once
  // shows what it costs T, R and V, e.g. whether R and V predict as well without a task
  // entity as with it (inspect-filter).
  PredictorErrors errors_with(const GuidanceBatch& batch, const torch::Tensor& keep);

  std::vector<torch::Tensor> split_parameters() const { return {split_logits_}; }
  std::vector<torch::Tensor> predictor_parameters() const;
  const GuidanceModelOptions& options() const { return options_; }

 private:
  torch::Tensor transition(const torch::Tensor& obs, const torch::Tensor& joint_action);
  torch::Tensor reward(const torch::Tensor& obs, const torch::Tensor& joint_action);
  torch::Tensor value(const torch::Tensor& obs);
  // [B] 1 for the rows the split is tested on.
  torch::Tensor split_rows(const GuidanceBatch& batch) const;

  GuidanceModelOptions options_;
  torch::Tensor split_logits_;  // [types, ties, 3] (ties = O untied)
  torch::Tensor agent_type_;    // [N] int64
  torch::Tensor feature_tie_;   // [O] int64, defined when tied
  Mlp transition_{nullptr}, reward_{nullptr}, value_{nullptr};
};
TORCH_MODULE(GuidanceModel);

// log p(O=1 | x) = -sum_f w[f] x_f^2 per row, and its gradient -2 w x (x, w broadcast).
torch::Tensor purity_log_prob(const torch::Tensor& x, const torch::Tensor& noise_weight);
torch::Tensor purity_gradient(const torch::Tensor& x, const torch::Tensor& noise_weight);

}  // namespace utopia::modules
