// UTOPIA and Dreamer-MA (and the paper's Table 1 variants): one learner whose
// switches are ModelBasedOptions. Each training round after new episodes:
//   1. world-model step(s): sample episodes from replay (whole, or chunks of
//      world_model.sequence_length steps); purify every row in one
//      batched call (context: last action, agent id and the model state h_t cached in
//      replay from acting time, refreshed whenever the world model passes over that
//      step); one gradient step each for the denoiser (or VAE), the guidance model
//      and the world model on the purified sequences;
//   2. behaviour phase(s): imagine from that pass's posterior states and update the
//      shared actor and the centralised critic by PPO (or Dreamer's actor-critic).
// With behaviour.real_episodes, every that many collected episodes also train the actor
// and the critic by PPO on the real episodes themselves.
// Acting: h_t = GRU(h_{t-1}, z_{t-1}, a_{t-1}); purify o_t with h_t as context; the
// posterior z_t from the embedded purified state; a_i ~ pi(. | o^_i, id) under the
// true availability mask. The first `prefill_steps` env steps act uniformly at random.
//
// Index convention: the design's "h^{t-1}" (the state summarising s^_{t-1}) is the
// RSSM's deterministic state h_t computed from (h_{t-1}, z_{t-1}, a_{t-1}) before o_t
// is seen; the first step uses the zero state and a zero action, in acting and training.
#pragma once

#include <functional>
#include <memory>
#include <random>
#include <vector>

#include <ATen/core/Generator.h>
#include <torch/optim/adam.h>

#include "envs/env.h"
#include "modules/policy_net.h"
#include "modules/value_normalizer.h"
#include "utopia/algos/algorithm.h"
#include "utopia/algos/model_based/imagination.h"
#include "utopia/algos/model_based/model_based_options.h"
#include "utopia/algos/model_based/model_replay.h"
#include "utopia/algos/model_based/purifier.h"
#include "utopia/algos/model_based/real_episodes.h"
#include "utopia/algos/model_based/world_model.h"
#include "utopia/algos/ppo/return_scale.h"
#include "utopia/algos/weight_average.h"

namespace utopia::algos {

class ModelBased final : public Algorithm {
 public:
  ModelBased(const envs::EnvSpec& spec, ModelBasedOptions options, uint64_t seed);

  void begin_episodes(int num_envs) override;
  void act(const float* obs, const uint8_t* avail, int num_envs, int64_t env_steps, bool explore,
           std::vector<int64_t>& actions) override;
  void observe(const data::EpisodeBatch& batch) override;
  std::vector<MetricRow> train(int64_t env_steps, int64_t episodes) override;
  void set_interrupt(std::function<bool()> interrupt) override {
    interrupt_ = std::move(interrupt);
  }
  bool updates_pending() const override { return plan_done_ < plan_rounds_; }
  std::vector<std::string> metric_names() const override;
  void save(torch::serialize::OutputArchive& archive) const override;
  void load(torch::serialize::InputArchive& archive) override;
  std::vector<float> parameter_snapshot() const override;
  void join(distributed::Group& group) override;

  // For inspect-filter and tests.
  Purifier& purifier() { return *purifier_; }
  WorldModel& world_model() { return world_model_; }
  modules::PolicyNet& actor() { return actor_; }
  const ModelBasedOptions& options() const { return options_; }
  int64_t horizon() const;
  int64_t replay_size() const { return replay_.size(); }
  // Normalised observations and purifier contexts of every observed step of up to
  // `max_episodes` replay episodes: ([R, N, O], [R, N, C]).
  std::pair<torch::Tensor, torch::Tensor> replay_rows(int64_t max_episodes);
  // The guidance model's transitions (every real step) of up to `max_episodes` replay
  // episodes, as its training batches hold them but not subsampled.
  modules::GuidanceBatch replay_guidance_batch(int64_t max_episodes);

 private:
  struct Sample {
    std::vector<int64_t> slots;
    data::EpisodeTensors data;
    torch::Tensor x0, context, valid;  // normalised obs [B, T+1, N, O], [B, T+1, N, C], [B, T+1]
    torch::Tensor returns;             // [B, T] discounted returns (the guidance value target)
    torch::Tensor from_start;          // [B] 1 where the sequence starts at the episode's start
    // [B, T+1] the real discounted reward over the horizon from each step (diagnostics),
    // computed on whole episodes before any cut.
    torch::Tensor real_return;
  };
  Sample sample_batch(const std::vector<int64_t>& slots);
  // Cuts each sequence to world_model.sequence_length steps (see WorldModelConfig).
  void cut_to_chunks(Sample& s);
  // Zero steps appended to every sequence up to `steps` (data parallel: every rank's
  // draws for a batch then have one shape).
  static void pad_to_steps(Sample& s, int64_t steps);
  // [B, T+1, N, O]; the noise's rows are the valid steps.
  torch::Tensor purify_valid(const Sample& s, const modules::BatchNoise& noise);
  WorldModelBatch world_model_batch(const Sample& s, const torch::Tensor& s_hat) const;
  // Every step of `s` as the guidance model's transitions (all_guidance_rows), then a
  // random subset of at most diffusion.batch_rows / N of the real ones, with the random
  // contexts of guidance.context_dropout (guidance_batch).
  modules::GuidanceBatch all_guidance_rows(const Sample& s) const;
  modules::GuidanceBatch guidance_batch(const Sample& s);
  // A random subset of `rows` (indices of steps, laid out among the ranks' as `layout`)
  // of at most diffusion.batch_rows / N over all ranks: this rank's part, and where it
  // sits in the subset.
  modules::PickedRows at_most_batch_rows(const torch::Tensor& rows,
                                         const modules::RowLayout& layout);
  // The generator of the update draws (every rank's in the same state when data
  // parallel), over rows laid out as `layout`.
  modules::BatchNoise update_noise(modules::RowLayout layout);
  at::Generator& update_generator() { return group_ ? shared_generator_ : generator_; }
  MetricRow model_update(ImaginationStart& starts);
  MetricRow behaviour_update(const ImaginationStart& starts);
  // PPO on the pending real episodes (behaviour.real_episodes); `fine_tuning`: past the
  // end of imagination, with algo.fine_tune's settings.
  MetricRow real_update(bool fine_tuning);
  // The actor's and critic's learning rates at the last env step under behaviour.lr_schedule,
  // times `scale`.
  void schedule_behaviour_lr(double scale = 1.0);
  // The entropy coefficient and learning rate as the row's metrics, where they vary.
  void add_schedule_metrics(MetricRow& m, double entropy_coef) const;
  bool logs_actor_lr() const {
    return options_.behaviour.ppo.lr_schedule != LrSchedule::constant ||
           options_.fine_tune.lr_scale != 1.0;
  }
  struct ValueTargets {
    torch::Tensor advantages;   // scaled as behaviour.advantage_scale says
    torch::Tensor returns;      // in the critic's scale
    torch::Tensor raw_returns;  // in the reward's scale
  };
  // GAE over trajectories [S, H] from the critic's raw outputs [S, H+1]; updates the value
  // normaliser (and the return scale) with the returns.
  ValueTargets value_targets(const torch::Tensor& raw_values, const torch::Tensor& reward,
                             const torch::Tensor& terminated, const torch::Tensor& alive);
  // The newest episodes (not yet trained on) as a held-out set: the world model's loss per
  // head on them and, with the dynamic horizon, the one-step error that sets it.
  MetricRow evaluate_new_episodes(const std::vector<int64_t>& new_slots);
  // Mean split weights (w_x, w_y, w_z) per observation feature group (guided purifier).
  MetricRow split_metrics() const;
  // Makes the rounds of the current plan not made yet (each a world-model update and its
  // share of the behaviour phases), asking interrupt_ before each.
  void run_plan(std::vector<MetricRow>& rows);
  // Acting's mean milliseconds per call since the last report, into the first row.
  void add_act_time(std::vector<MetricRow>& rows);
  // This batch of training episodes is played greedily (behaviour.greedy_episodes_every).
  bool greedy_batch(int64_t env_steps) const;
  // train() without the greedy average's update.
  std::vector<MetricRow> train_batch(int64_t env_steps);
  // Moves the greedy average towards the weights, by the env steps since its last move.
  void update_greedy_average();
  // The counters and running sums a checkpoint holds, by checkpoint key (non-const
  // pointers: save() only reads through them).
  std::vector<std::pair<std::string, int64_t*>> counters() const;
  std::vector<std::pair<std::string, double*>> reals() const;
  std::vector<std::pair<std::string, int64_t*>> plan() const;  // keys absent before plans
  // Non-const pointers: save() and parameter_snapshot() only read through them.
  std::vector<std::pair<std::string, torch::nn::Module*>> all_modules() const;
  std::vector<std::pair<std::string, torch::optim::Optimizer*>> all_optimizers() const;

  ModelBasedOptions options_;
  int64_t n_agents_, n_actions_, obs_dim_, limit_;
  std::unique_ptr<Purifier> purifier_;
  WorldModel world_model_{nullptr};
  modules::PolicyNet actor_{nullptr}, critic_{nullptr};
  modules::ValueNormalizer value_norm_{nullptr};
  ReturnScale return_scale_;  // behaviour.advantage_scale return_range
  std::unique_ptr<torch::optim::Adam> world_model_optimizer_, actor_optimizer_, critic_optimizer_;
  std::mt19937_64 rng_;      // acting, replay sampling
  at::Generator generator_;  // every torch sampling op of training and exploring
  // Data parallel: the update draws, made for the global batch (modules::BatchNoise).
  // Rank 0's generator_ state at join(); generator_ stays this rank's own (acting).
  at::Generator shared_generator_;
  // Greedy acting draws its diffusion and latent noise from a generator reseeded at every
  // begin_episodes(): evaluation is a function of the parameters alone and leaves the
  // training generator untouched.
  at::Generator greedy_generator_;
  // Diagnostics draw from their own generator, reseeded from the update count at each
  // use: they leave the training numbers as they were and need no checkpoint state.
  at::Generator diagnostics_generator_;
  std::vector<envs::ObsFeatureGroup> feature_groups_;
  ModelReplay replay_;  // episodes with their acted-on model states and returns
  std::vector<int64_t> new_slots_;
  int64_t batches_observed_ = 0;  // batches of training episodes observed
  double model_credit_ = 0, behaviour_credit_ = 0;
  // One batch's updates: plan_rounds_ world-model updates and plan_phases_ behaviour
  // phases spread over them, plan_done_ rounds of which are made (all: no plan pending).
  int64_t plan_rounds_ = 0, plan_phases_ = 0, plan_done_ = 0;
  std::function<bool()> interrupt_;
  int64_t last_env_steps_ = 0, model_updates_ = 0, behaviour_updates_ = 0;
  double error_ema_ = -1;  // held-out one-step error, < 0 before the first measurement
  double act_seconds_ = 0;
  int64_t act_calls_ = 0;
  // Acting state per env.
  torch::Tensor deter_, stoch_;
  std::vector<int64_t> last_actions_;
  std::vector<float> act_context_;                  // [num_envs, T+1, deter] h_t as acted on
  RealEpisodes real_episodes_{RealEpisodeShape{}};  // behaviour.real_episodes > 0 only
  // The moving average of the acting modules' weights (behaviour.greedy_weights), moved
  // after every completed batch of updates; it never feeds back into training.
  WeightAverage greedy_average_;
  int64_t greedy_average_env_steps_ = 0;  // env steps at its last move
  int64_t act_step_ = 0;
  int act_envs_ = 0;
  std::vector<double> probs_;
  distributed::Group* group_ = nullptr;  // data parallel (join); null: one process
};

}  // namespace utopia::algos
