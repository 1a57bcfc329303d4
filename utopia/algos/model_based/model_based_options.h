// Options of the model-based learners (UTOPIA, Dreamer-MA and the paper's ablations:
// one code path, these switches). Defaults follow ../shared/design/utopia-algorithm.md,
// sized for a CPU where DreamerV3's sizes would not train in useful time:
// GRU 128 (DreamerV3 512+), 16 x 16 latents (32 x 32), 256 imagination starts (1024),
// 5 guided reverse steps (D = 20, purify_from 5).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "modules/diffusion_schedule.h"
#include "modules/guidance_model.h"
#include "utopia/algos/ppo/ppo_options.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

// The config's string switches, parsed once into these.
enum class PurifierKind {
  guided_diffusion,  // UTOPIA
  diffusion,         // the no-guidance ablation
  vae_shared,        // a VAE shared by agents
  shared_encoder,    // Dreamer-MA: no purification, a per-agent encoder in the world model
  identity,          // no purification, one encoder of the joint observation
};
enum class DiffusionSampler { ddpm, ddim };
enum class GuidanceStep {
  first_order,  // mu + s Sigma g(mu)
  exact,        // mu / (1 + 2 s w Sigma)
};
enum class RewardHead {
  two_hot,  // symlog two-hot bins (DreamerV3)
  mse,
};
enum class HorizonMode { dynamic, fixed };
// What the actor sees when acting in the real env. Imagination always feeds it the world
// model's decoded observation D(s, id); `decoded` acts on the same function of the
// posterior state, so acting and training see one input distribution; `purified` acts on
// the purifier's output itself.
enum class ActorInput { purified, decoded };
// The noise of acting in the real env, set apart for exploring (training episodes) and for
// greedy (evaluation) acting. `sampled` draws the purifier's and the posterior's noise (from
// the acting or the greedy generator); `none` makes the acting policy's input a function of
// the observations alone: the purifier starts from the scaled observation and follows the
// reverse process's means, the posterior takes its mode. Exploring still samples actions.
enum class PurifyNoise { sampled, none };
// The policy the update on real episodes clips its ratio around. `acting`: the one that
// collected them (PPO's ratio against the behaviour policy). `proximal`: the actor as the
// update starts (decoupled PPO, Hilton et al. 2021, with the acting policy's importance
// weight left out): imagination's phases move the actor between acting and this update,
// and around the acting policy that drift alone fills the clip range.
enum class RealRatio { acting, proximal };
// The weights greedy (evaluation) acting uses: the live ones, their exponential moving
// average over env steps (WeightAverage; purifier, world model and actor), or the actor's
// average alone with the live purifier and world model: the averaged actor then reads the
// inputs the live purifier gives, as the actor it averages did in training, where the
// averaged purifier's outputs are ones no actor was trained on.
enum class GreedyWeights { current, average, actor_average };
// How the behaviour's advantages are scaled. `batch_std`: standardised over each batch's
// alive steps (PPO's habit). `return_range`: divided by max(1, S), S the moving 5-95
// percentile spread of the returns (DreamerV3; algos::ReturnScale), which leaves small
// advantages small when the returns carry no signal.
enum class AdvantageScale { batch_std, return_range };
enum class BehaviourAlgo {
  ppo,
  actor_critic,  // Dreamer-style REINFORCE on lambda-returns
};
const char* to_string(PurifierKind kind);

struct DiffusionConfig {
  int64_t steps = 20;  // D
  modules::BetaSchedule schedule = modules::BetaSchedule::cosine;
  int64_t purify_from = 5;  // d*: the real observation is noised to this step
  DiffusionSampler sampler = DiffusionSampler::ddpm;  // ddim: deterministic, ddim_steps jumps
  int64_t ddim_steps = 3;
  std::vector<int64_t> widths = {128, 64};
  // Context includes the RSSM state h_t (else own last action and id only). On by default:
  // mmdp's 50-episode protocol needs it (quickstart end step 5 with it, 14.5 without);
  // the filter check turns it off, as with h_t the denoiser outputs the model's prediction.
  bool condition_on_global = true;
  double lr = 1e-3;
  int64_t batch_rows = 1024;  // observation rows per diffusion/guidance step
};

// The largest guidance.purity_power a config or an inspect-filter sweep may set.
inline constexpr double kMaxPurityPower = 64.0;

enum class SplitTying { feature, entity };

struct GuidanceConfig {
  double scale = 10.0;
  GuidanceStep step = GuidanceStep::first_order;
  double beta = 1e-2;  // bottleneck on sum_f w_x[f]
  // The purity term weighs feature f by (w_y[f] + w_z[f])^purity_power (1: the paper's).
  double purity_power = 1.0;
  int64_t hidden = 128;
  double lr = 1e-3;          // predictors
  double split_lr = 1e-2;    // split logits
  int64_t split_warmup = 0;  // world-model updates that train the predictors before the split
  // divergence (the design's) or held_out: the predictors train on the replay slots of
  // even index, the split is tested on the odd ones against the real targets.
  modules::SplitTest split_test = modules::SplitTest::divergence;
  // With held_out: each feature drops to its mean with this probability, independently,
  // in R's and V's training inputs and in the z test's context (0: never).
  double context_dropout = 0.0;
  // feature: every feature has its own split (the design's); entity: the features that
  // describe one entity (envs::obs_feature_entities, e.g. enemy0's dist, dx, dy, health)
  // share one, so the bottleneck cannot keep one of several redundant features and drop
  // the rest.
  SplitTying split_tying = SplitTying::feature;
  // How the split's tests drop a part: scaled by its weights (the design's) or sampled
  // whole with them as probabilities (modules::SplitDrop).
  modules::SplitDrop split_drop = modules::SplitDrop::scale;
  double gate_temperature = 0.5;  // the sampled drops' relaxed Bernoulli
  // With held_out: the predictors train on the full observations (the design's) or on
  // the split's own drops, sampled (modules::PredictorDrop).
  modules::PredictorDrop predictor_drop = modules::PredictorDrop::none;
  double drop_floor = 0.0;  // the sampled drops' least drop probability (modules::GuidanceModel)
  double predictor_drop_fraction = 1.0;  // of the split's drop probability (modules::GuidanceModel)
};

struct WorldModelConfig {
  int64_t deter = 128;
  int64_t hidden = 128;
  int64_t groups = 16;
  int64_t classes = 16;
  bool gaussian = false;
  int64_t gaussian_dim = 32;
  int64_t embed = 128;
  double unimix = 0.01;
  double kl_dynamics = 0.5;
  double kl_representation = 0.1;
  double free_bits = 1.0;
  RewardHead reward_head = RewardHead::two_hot;
  double lr = 3e-4;
  double grad_clip = 1000.0;
  int64_t batch_size = 16;  // sequences per world-model step
  // Steps per sequence: 0 trains on whole episodes (cut to the longest of the batch);
  // L > 0 on chunks of L steps of the sampled episodes (MAMBA: 40 x 20), each started
  // from the zero state as an episode is. A chunk's start is uniform over the episode's
  // steps and clipped to keep L steps inside it, so every step, the last included, is
  // covered about equally often.
  int64_t sequence_length = 0;
  double eval_error_ema = 0.9;  // smoothing of the held-out one-step error (dynamic horizon)
};

struct HorizonConfig {
  HorizonMode mode = HorizonMode::dynamic;
  int64_t min = 5;
  int64_t max = 50;
  int64_t fixed = 15;
  // Dynamic rule: H = min + (max - min) * clamp(1 - error / error_scale, 0, 1), with error
  // the held-out one-step error of the decoded purified observation relative to its variance.
  double error_scale = 0.5;
};

// The behaviour phase's PPO defaults: 4 epochs x 4 mini-batches over imagined starts.
inline PpoOptions behaviour_ppo_defaults() {
  PpoOptions p;
  p.ppo_epochs = 4;
  p.num_mini_batch = 4;
  return p;
}

struct BehaviourConfig {
  BehaviourAlgo algo = BehaviourAlgo::ppo;
  int64_t starts = 256;  // imagined trajectories per behaviour phase
  // Epochs, mini-batches, clipping, losses, GAE (MAPPO's keys). actor_critic: one step,
  // no clipping.
  PpoOptions ppo = behaviour_ppo_defaults();
  double lr = 5e-4;
  double critic_lr = 5e-4;
  int64_t hidden = 128;
  double avail_threshold = 0.5;  // predicted availability above this is available
  // Imagination's and the real update's advantages (one scale, updated by both).
  AdvantageScale advantage_scale = AdvantageScale::batch_std;
  // With batch_std: the standardisation divides by max(std, this), in the returns' units,
  // so a batch without signal (the critic's noise alone) is not scaled up to unit steps.
  // 0: plain standardisation.
  double advantage_min_std = 0;
  ActorInput actor_input = ActorInput::purified;
  // The actor's input also holds the agent's own last action (one-hot, zeros at an
  // episode's first step), as pymarl's agents' inputs do on SMAC: one step of memory for a
  // policy that has none. Tried on 3m against greedy agents stepping east, west, east ...;
  // it did not stop that or hold the greedy win rate (docs/results.md, 24th session).
  bool actor_last_action = false;
  PurifyNoise greedy_noise = PurifyNoise::sampled;
  PurifyNoise explore_noise = PurifyNoise::sampled;
  // After every `real_episodes` episodes the actor collected (prefill's excluded), one PPO
  // update of the actor and the critic on those episodes themselves, MAPPO's update beside
  // imagination's: the old log-probabilities are the acting policy's, the critic values the
  // posterior model states acting saw, `real_epochs` epochs of `real_mini_batch`
  // mini-batches. 0: imagination only (the paper's method). Data parallel: each rank's own
  // episodes, the gradients averaged over the ranks.
  int64_t real_episodes = 0;
  int64_t real_epochs = 15;
  int64_t real_mini_batch = 1;
  RealRatio real_ratio = RealRatio::acting;
  // > 0: the real update stops at the first mini-batch whose approx KL to its old policy
  // exceeds this (PpoUpdateOptions::target_kl). With real_ratio acting the old policy is
  // the acting one, which imagination has already moved from, so the update may stop at
  // once; proximal measures from the policy the update starts at. 0: all real_epochs.
  double real_target_kl = 0;
  // k > 0: every k-th batch of training episodes (one episode per env) after the prefill is
  // played as evaluation plays, greedy actions under greedy_noise and greedy_weights (with
  // the acting generator). It goes into the replay, so the world model and imagination's
  // starts cover the states the greedy policy reaches, but not into the real update, whose
  // ratio needs the sampling policy's probabilities. The training episodes' metrics
  // (charts/*) count these episodes too. 0: every training episode samples.
  int64_t greedy_episodes_every = 0;
  GreedyWeights greedy_weights = GreedyWeights::current;
  // The average's half-life in env steps. It is kept (and checkpointed) whichever weights
  // greedy acting uses, so `utopia eval --set algo.behaviour.greedy_weights=...` can
  // compare the two on one run.
  double greedy_average_half_life = 1000;
};

// The real update's settings once imagination has ended: real updates of batches that start
// at or past behaviour_updates_until, when the real update alone trains the actor and critic
// (model-free fine-tuning). They do not touch the run before it, so a run resumed from a
// checkpoint at the end with other values equals a run started with them. Unset, the
// behaviour's own (the config resolves them to its values, so config.json shows them).
struct FineTuneConfig {
  double lr_scale = 1.0;  // multiplies the behaviour's (scheduled) actor and critic rates
  std::optional<int64_t> real_epochs;
  std::optional<double> real_target_kl;  // as behaviour.real_target_kl
};

struct ModelBasedOptions {
  PurifierKind purifier = PurifierKind::guided_diffusion;
  DiffusionConfig diffusion;
  GuidanceConfig guidance;
  WorldModelConfig world_model;
  HorizonConfig horizon;
  BehaviourConfig behaviour;
  FineTuneConfig fine_tune;
  int64_t vae_latent = 16;  // vae_shared: latent size per agent
  double vae_beta = 1.0;
  double vae_lr = 1e-3;
  int64_t prefill_steps = 5000;            // uniform random actions before learning starts
  double model_updates_per_step = 0.0625;  // world-model (+ diffusion, guidance) steps per env step
  double behaviour_updates_per_step = 0.0625;  // behaviour phases per env step
  // The env step after which each kind of update stops (0: never). Past
  // behaviour_updates_until the actor and critic learn from the real update alone
  // (behaviour.real_episodes), as model-free fine-tuning of the policy imagination trained;
  // past model_updates_until the world model, purifier and split stop too.
  int64_t behaviour_updates_until = 0;
  int64_t model_updates_until = 0;
  int64_t replay_episodes = 5000;
  double return_gamma = 0.99;  // the guidance V target
};

// Reads the `algo` section for `name` ("utopia" or "dreamer_ma").
ModelBasedOptions parse_model_based_options(ConfigReader& config, const std::string& name);

}  // namespace utopia::algos
