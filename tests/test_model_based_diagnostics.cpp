// The model-based learners' diagnostics: truncated returns on hand values, and on a
// deterministic toy whose world model is trained until exact, the imagined return equals
// the real return of the same starts' episodes; held-out losses per head, the phase KL
// and the split weights per feature group are logged.
#include <algorithm>
#include <cmath>
#include <memory>
#include <sstream>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "envs/env.h"
#include "model_based_test_util.h"
#include "modules/agent_id.h"
#include "utopia/algos/model_based/imagination.h"
#include "utopia/algos/model_based/model_based.h"
#include "utopia/algos/model_based/sequence_chunks.h"
#include "utopia/runner/episode_runner.h"

using namespace utopia;

namespace {

// Two agents, two actions that change nothing; the observation is the step as a
// one-hot; the reward at step t is t + 1; the episode terminates after 4 steps.
class CountdownEnv final : public envs::Env {
 public:
  CountdownEnv() {
    spec_.name = "countdown";
    spec_.n_agents = 2;
    spec_.obs_dim = kSteps + 1;
    spec_.state_dim = kSteps + 1;
    spec_.n_actions = 2;
    spec_.episode_limit = kSteps;
  }
  const envs::EnvSpec& spec() const override { return spec_; }
  void reset(uint64_t /*seed*/) override { t_ = 0; }
  envs::StepResult step(const int64_t* /*actions*/) override {
    envs::StepResult r;
    r.reward = static_cast<float>(t_ + 1);
    ++t_;
    r.terminated = t_ == kSteps;
    return r;
  }
  void write_obs(float* out) const override {
    std::fill(out, out + 2 * spec_.obs_dim, 0.0f);
    out[t_] = out[spec_.obs_dim + t_] = 1.0f;
  }
  void write_state(float* out) const override {
    std::fill(out, out + spec_.state_dim, 0.0f);
    out[t_] = 1.0f;
  }
  void write_avail_actions(uint8_t* out) const override { std::fill(out, out + 4, uint8_t{1}); }
  int episode_step() const override { return t_; }

  static constexpr int kSteps = 4;

 private:
  envs::EnvSpec spec_;
  int t_ = 0;
};

// A learner on `num_envs` copies of the countdown, trained one batch of episodes at a time.
struct CountdownRun {
  CountdownRun(const algos::ModelBasedOptions& options, int num_envs)
      : runner([] { return std::make_unique<CountdownEnv>(); }, num_envs, 1),
        learner(runner.spec(), options, 1) {}
  // One episode per env, observed and trained on: the rows train() returned.
  std::vector<MetricRow> train_one_batch() {
    data::EpisodeBatch batch;
    env_steps += runner.run(learner, env_steps, true, &batch).env_steps;
    episodes += batch.n_episodes;
    learner.observe(batch);
    return learner.train(env_steps, episodes);
  }

  runner::EpisodeRunner runner;
  algos::ModelBased learner;
  int64_t env_steps = 0, episodes = 0;
};

}  // namespace

TEST_CASE("truncated returns on hand values", "[algos][diagnostics]") {
  auto reward = torch::tensor({1.0f, 2.0f, 3.0f}).view({1, 3});
  // gamma 0.5, horizon 2: 1 + 0.5 * 2, 2 + 0.5 * 3, 3, and 0 after the last step.
  auto out = algos::truncated_returns(reward, 0.5, 2);
  REQUIRE(out.sizes() == torch::IntArrayRef({1, 4}));
  REQUIRE(out[0][0].item<float>() == 2.0f);
  REQUIRE(out[0][1].item<float>() == 3.5f);
  REQUIRE(out[0][2].item<float>() == 3.0f);
  REQUIRE(out[0][3].item<float>() == 0.0f);
  // A horizon past the end sums everything: 1 + 0.5 * 2 + 0.25 * 3 = 2.75.
  REQUIRE(algos::truncated_returns(reward, 0.5, 10)[0][0].item<float>() == 2.75f);
}

TEST_CASE("diagnostics: an exact world model imagines the real return of its starts",
          "[algos][diagnostics]") {
  // Whole episodes, and chunks of 2 steps: the real return still runs to the episode's
  // end, past the chunk, as the imagined one does.
  const int64_t sequence_length = GENERATE(0, 2);
  INFO("sequence_length " << sequence_length);
  torch::manual_seed(3);
  algos::ModelBasedOptions o = test::small_model_based_options(32);
  o.world_model.sequence_length = sequence_length;
  o.purifier = algos::PurifierKind::shared_encoder;
  o.world_model.lr = 3e-3;
  o.horizon.mode = algos::HorizonMode::fixed;
  o.horizon.fixed = 6;  // past the episode: the model's termination is tested too
  o.behaviour.starts = 64;
  o.model_updates_per_step = 4;
  o.behaviour_updates_per_step = 0.25;
  CountdownRun run(o, 2);
  std::vector<MetricRow> last;
  while (run.episodes < 120) last = run.train_one_batch();
  double imagined = -1, real = -1;
  bool heldout = false, phase_kl = false;
  for (const auto& row : last) {
    if (row.count("diagnostics/imagined_return")) {
      imagined = row.at("diagnostics/imagined_return");
      real = row.at("diagnostics/real_return");
    }
    if (row.count("heldout/reward_loss")) {
      heldout = true;
      REQUIRE(row.count("heldout/decoder_loss"));
      REQUIRE(row.count("heldout/cont_loss"));
      REQUIRE(row.count("heldout/avail_loss"));
    }
    if (row.count("behaviour/phase_kl")) {
      phase_kl = true;
      REQUIRE(row.at("behaviour/phase_kl") > 0.0);  // a PPO phase moves the policy
    }
  }
  REQUIRE(heldout);
  REQUIRE(phase_kl);
  // Starts are non-terminal steps t = 0..3 of the real episodes: their real returns range
  // from 4 (t = 3) to 1 + 2 g + 3 g^2 + 4 g^3 = 9.80 (t = 0), g = 0.99.
  REQUIRE(real > 4.0);
  REQUIRE(real < 9.81);
  INFO("imagined " << imagined << ", real " << real);
  // On whole episodes the model is exact: 0.01-0.02% off at 120 episodes (OpenBLAS's
  // Haswell and Zen kernels alike). On 2-step chunks it learns the dynamics of two steps
  // from the zero state and imagination rolls six from there: its error moved between
  // 0.04% and 11% from one log point to the next over 240 episodes, on both kernel sets.
  // A real return cut at the chunk's end would be 47% low (a mean of 3.99 against 7.58
  // over the chunks' starts), so 10% still tells the two apart.
  const double tolerance = sequence_length == 0 ? 0.01 : 0.10;
  REQUIRE(std::abs(imagined - real) < tolerance * real);
  // Dreamer-MA has no split, so no split columns.
  for (const auto& name : run.learner.metric_names()) REQUIRE(name.rfind("split/", 0) != 0);
}

TEST_CASE("diagnostics: UTOPIA logs its split weights per feature group", "[algos][diagnostics]") {
  torch::manual_seed(4);
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.behaviour.starts = 16;
  o.model_updates_per_step = 0.25;
  o.behaviour_updates_per_step = 0.25;
  CountdownRun run(o, 1);
  const auto names = run.learner.metric_names();
  for (const char* name : {"split/task/w_x", "split/task/w_y", "split/task/w_z"})
    REQUIRE(std::count(names.begin(), names.end(), name) == 1);
  const auto rows = run.train_one_batch();
  REQUIRE(rows.size() >= 2);
  const MetricRow& row = rows.back();
  // The split is a softmax over (x, y, z) per feature: its group means sum to 1, and it
  // starts out favouring x, the task-relevant part.
  const double x = row.at("split/task/w_x"), y = row.at("split/task/w_y"),
               z = row.at("split/task/w_z");
  REQUIRE(x + y + z == Approx(1.0));
  REQUIRE(x > y);
  REQUIRE(x > z);
}

TEST_CASE("the split stays at its initial weights through guidance.split_warmup updates",
          "[algos][diagnostics]") {
  // Initial logits (2, 0, 0): w_x = e^2 / (e^2 + 2), w_y = w_z = 1 / (e^2 + 2).
  const double e2 = std::exp(2.0), initial_x = e2 / (e2 + 2.0), initial_z = 1.0 / (e2 + 2.0);
  const auto last_split = [](int64_t warmup) {
    torch::manual_seed(4);
    algos::ModelBasedOptions o = test::small_model_based_options(16);
    o.behaviour.starts = 16;
    o.model_updates_per_step = 0.25;  // 4 world-model updates (16 steps) in the batch
    o.behaviour_updates_per_step = 0.25;
    o.guidance.split_warmup = warmup;
    CountdownRun run(o, 1);
    return run.train_one_batch().back();
  };
  const MetricRow held = last_split(1000);
  REQUIRE(held.at("split/task/w_x") == Approx(initial_x).epsilon(1e-6));
  REQUIRE(held.at("split/task/w_z") == Approx(initial_z).epsilon(1e-6));
  const MetricRow trained = last_split(0);
  REQUIRE(std::abs(trained.at("split/task/w_x") - initial_x) > 1e-3);
}

TEST_CASE("behaviour.actor_input decoded: the actor acts on the decoder's output",
          "[algos][diagnostics]") {
  // With the decoder's parameters zeroed its output is 0 for every agent and step, so the
  // greedy joint action is the actor's on (0, id_i) at every step, whatever the agents see.
  torch::manual_seed(6);
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.behaviour.actor_input = algos::ActorInput::decoded;
  CountdownRun run(o, 1);
  {
    torch::NoGradGuard no_grad;
    for (auto& item : run.learner.world_model()->named_parameters())
      if (item.key().rfind("decoder", 0) == 0) item.value().zero_();
  }
  auto zeros = torch::zeros({1, 2, CountdownEnv::kSteps + 1});
  auto logits =
      std::get<0>(run.learner.actor()->forward(modules::append_agent_id(zeros), torch::Tensor()));
  auto expected = logits.argmax(-1).view({2});
  data::EpisodeBatch batch;
  run.runner.run(run.learner, 0, /*explore=*/false, &batch);
  REQUIRE(batch.length[0] == CountdownEnv::kSteps);
  for (int t = 0; t < CountdownEnv::kSteps; ++t)
    for (int i = 0; i < 2; ++i)
      REQUIRE(batch.actions[static_cast<size_t>(2 * t + i)] == expected[i].item<int64_t>());
}

TEST_CASE("behaviour.actor_last_action: the actor acts on its last action too",
          "[algos][diagnostics]") {
  // The decoder zeroed and the decoded input: the actor sees (0, own last action, id_i).
  // Its layers are set by hand so that logit 0 is 1 if the last action was 1 and logit 1
  // is 1 if it was 0 (both 0 at the first step, where the last action is zeros and the
  // argmax takes the first): the greedy actions alternate 0, 1, 0, 1. A memoryless actor
  // would play 0 at every step.
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.behaviour.actor_input = algos::ActorInput::decoded;
  o.behaviour.actor_last_action = true;
  const int64_t dim = CountdownEnv::kSteps + 1;
  CountdownRun run(o, 1);
  {
    torch::NoGradGuard no_grad;
    for (auto& item : run.learner.world_model()->named_parameters())
      if (item.key().rfind("decoder", 0) == 0) item.value().zero_();
    auto p = run.learner.actor()->named_parameters();
    REQUIRE(p["fc1.weight"].size(1) == dim + 2 + 2);  // observation, last action, id
    for (const char* name :
         {"fc1.weight", "fc1.bias", "fc2.weight", "fc2.bias", "head.weight", "head.bias"})
      p[name].zero_();
    p["fc1.weight"][0][dim + 0] = 1.0f;  // hidden 0: the last action was 0
    p["fc1.weight"][1][dim + 1] = 1.0f;  // hidden 1: it was 1
    p["fc2.weight"][0][0] = 1.0f;
    p["fc2.weight"][1][1] = 1.0f;
    p["head.weight"][0][1] = 1.0f;
    p["head.weight"][1][0] = 1.0f;
  }
  data::EpisodeBatch batch;
  run.runner.run(run.learner, 0, /*explore=*/false, &batch);
  REQUIRE(batch.length[0] == CountdownEnv::kSteps);
  for (int t = 0; t < CountdownEnv::kSteps; ++t)
    for (int i = 0; i < 2; ++i) REQUIRE(batch.actions[static_cast<size_t>(2 * t + i)] == t % 2);
}

TEST_CASE("behaviour.greedy_noise and explore_noise none: acting is a function of the observations",
          "[algos][diagnostics]") {
  // With no noise the purifier starts from sqrt(abar_d*) x0 and takes the reverse
  // process's means; with the denoiser's output zero each mean is x_d / sqrt(alpha_d), and
  // the product of the alphas down to 1 is abar_d*: the purifier returns x0 itself, and
  // the greedy joint action is the actor's on the normalised observation at every step.
  torch::manual_seed(7);
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.purifier = algos::PurifierKind::diffusion;
  o.diffusion.purify_from = 15;  // noised far (sqrt(1 - abar) / sqrt(abar) about 2.4)
  o.behaviour.greedy_noise = algos::PurifyNoise::none;
  o.behaviour.explore_noise = algos::PurifyNoise::none;
  // 16 envs, 128 greedy decisions: with sampled noise some of them flip (checked).
  const int envs = 16;
  CountdownRun run(o, envs);
  {
    // Normalise by one batch's statistics, so the observation is on the scale of the
    // diffusion's noise.
    data::EpisodeBatch explored;
    run.runner.run(run.learner, 0, /*explore=*/true, &explored);
    run.learner.observe(explored);
  }
  {
    torch::NoGradGuard no_grad;
    for (auto& module : run.learner.purifier().modules())
      if (module.first == "denoiser")
        for (auto& p : module.second->parameters()) p.zero_();
  }
  const int64_t dim = CountdownEnv::kSteps + 1;
  auto obs = torch::zeros({CountdownEnv::kSteps, 2, dim});
  for (int64_t t = 0; t < CountdownEnv::kSteps; ++t) obs[t][0][t] = obs[t][1][t] = 1.0f;
  auto x0 = run.learner.purifier().normalizer()->normalize(obs);
  auto context = run.learner.purifier().context(torch::zeros({CountdownEnv::kSteps, 2, 2}),
                                                torch::zeros({CountdownEnv::kSteps, 16}));
  auto purified = run.learner.purifier().purify(x0, context, modules::BatchNoise::none());
  REQUIRE(torch::allclose(purified, x0, 1e-5, 1e-4));
  torch::Tensor expected;
  {
    torch::NoGradGuard no_grad;
    auto logits =
        std::get<0>(run.learner.actor()->forward(modules::append_agent_id(x0), torch::Tensor()));
    expected = logits.argmax(-1);  // [T, 2]
  }
  data::EpisodeBatch batch;
  run.runner.run(run.learner, 0, /*explore=*/false, &batch);
  const auto greedy = torch::tensor(batch.actions, torch::kInt64);  // [E, T, N]
  REQUIRE(greedy.numel() == envs * CountdownEnv::kSteps * 2);
  REQUIRE(torch::equal(greedy.view({envs, CountdownEnv::kSteps, 2}),
                       expected.unsqueeze(0).expand({envs, CountdownEnv::kSteps, 2})));

  // Exploring samples its actions, but from the actor on x0 itself: with the logits scaled
  // by 1e4 (the argmax unchanged) every sample is the argmax. With explore_noise sampled
  // the purifier's noise flips some of them (checked).
  {
    torch::NoGradGuard no_grad;
    run.learner.actor()->head()->weight.mul_(1e4);
    run.learner.actor()->head()->bias.mul_(1e4);
  }
  data::EpisodeBatch explored;
  run.runner.run(run.learner, int64_t{1} << 30, /*explore=*/true, &explored);
  const auto sampled = torch::tensor(explored.actions, torch::kInt64);
  REQUIRE(torch::equal(sampled.view({envs, CountdownEnv::kSteps, 2}),
                       expected.unsqueeze(0).expand({envs, CountdownEnv::kSteps, 2})));
}

TEST_CASE("behaviour.greedy_weights average: greedy acting uses the checkpointed average",
          "[algos][diagnostics]") {
  // A half-life of 1e-6 env steps: each completed batch moves the average all the way to
  // the weights, so after training it equals them. Negating the live actor's output layer
  // afterwards flips the live weights' first greedy action of every episode (2 actions,
  // both available; later ones see other last actions) and none of the average's.
  torch::manual_seed(3);
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.behaviour.greedy_noise = algos::PurifyNoise::none;
  o.behaviour.greedy_weights = algos::GreedyWeights::average;
  o.behaviour.greedy_average_half_life = 1e-6;
  o.model_updates_per_step = 0.25;
  o.behaviour_updates_per_step = 0.25;
  CountdownRun run(o, 4);
  for (int i = 0; i < 3; ++i) REQUIRE_FALSE(run.train_one_batch().empty());
  const auto greedy = [](runner::EpisodeRunner& runner, algos::ModelBased& learner) {
    data::EpisodeBatch batch;
    runner.run(learner, int64_t{1} << 30, /*explore=*/false, &batch);
    return batch.actions;
  };
  const std::vector<int64_t> before = greedy(run.runner, run.learner);
  REQUIRE(before.size() == size_t{4 * CountdownEnv::kSteps * 2});
  {
    torch::NoGradGuard no_grad;
    run.learner.actor()->head()->weight.neg_();
    run.learner.actor()->head()->bias.neg_();
  }
  REQUIRE(greedy(run.runner, run.learner) == before);

  std::stringstream saved;
  {
    torch::serialize::OutputArchive archive;
    run.learner.save(archive);
    archive.save_to(saved);
  }
  const auto reloaded = [&](algos::GreedyWeights weights) {
    algos::ModelBasedOptions options = o;
    options.behaviour.greedy_weights = weights;
    auto learner = std::make_unique<algos::ModelBased>(run.runner.spec(), options, 9);
    torch::serialize::InputArchive archive;
    saved.seekg(0);
    archive.load_from(saved);
    learner->load(archive);
    return learner;
  };
  auto averaged = reloaded(algos::GreedyWeights::average);
  REQUIRE(greedy(run.runner, *averaged) == before);  // the checkpoint holds the average
  // The actor's average alone: the live actor's flip is undone, as with the whole average.
  auto actor_averaged = reloaded(algos::GreedyWeights::actor_average);
  REQUIRE(greedy(run.runner, *actor_averaged) == before);
  auto live = reloaded(algos::GreedyWeights::current);
  const std::vector<int64_t> flipped = greedy(run.runner, *live);  // [E, T, N]
  for (size_t e = 0; e < 4; ++e)
    for (size_t i = 0; i < 2; ++i) {
      const size_t first = e * CountdownEnv::kSteps * 2 + i;
      REQUIRE(flipped[first] == 1 - before[first]);
    }
}

TEST_CASE("behaviour.greedy_episodes_every: every k-th training batch is played greedily",
          "[algos][diagnostics]") {
  // Every 4th batch of training episodes acts as evaluation does: its actions are the
  // evaluation's at the same weights, exactly. The untrained actor is near uniform (output
  // gain 0.01), so a sampled batch (4 envs x 4 steps x 2 agents) equals the argmax with a
  // chance of about 2^-32. No world-model updates; the real update on every sampled batch
  // moves the actor between batches, so each batch is compared with an evaluation just
  // before it. A greedy batch goes into the replay, not into the real update.
  torch::manual_seed(3);
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.behaviour.greedy_noise = algos::PurifyNoise::none;
  o.behaviour.greedy_episodes_every = 4;
  o.behaviour.real_episodes = 1;
  o.model_updates_per_step = 0;
  o.behaviour_updates_per_step = 0;
  CountdownRun run(o, 4);
  int64_t env_steps = 0;
  const auto play = [&](algos::ModelBased& learner, bool explore) {
    data::EpisodeBatch batch;
    const int64_t steps = run.runner.run(learner, env_steps, explore, &batch).env_steps;
    if (explore) env_steps += steps;
    return batch;
  };
  // Plays one training batch; true when its actions were the greedy ones.
  const auto train_batch = [&](algos::ModelBased& learner) {
    const std::vector<int64_t> evaluation = play(learner, false).actions;
    const data::EpisodeBatch batch = play(learner, true);
    learner.observe(batch);
    const std::vector<MetricRow> rows = learner.train(env_steps, 0);
    const bool greedy = batch.actions == evaluation;
    // The real update trains on every sampled batch and on no greedy one.
    REQUIRE(rows.size() == (greedy ? 0u : 1u));
    if (!greedy) REQUIRE(rows[0].count("time/real_ms") == 1);
    return greedy;
  };
  for (int b = 0; b < 6; ++b) {
    INFO("batch " << b);
    REQUIRE(train_batch(run.learner) == (b == 3));
    REQUIRE(run.learner.replay_size() == 4 * (b + 1));
  }
  // The count is in the checkpoint: a reloaded learner plays its 8th batch greedily, as
  // the run would have (a fresh one would sample its first two).
  std::stringstream saved;
  {
    torch::serialize::OutputArchive archive;
    run.learner.save(archive);
    archive.save_to(saved);
  }
  algos::ModelBased reloaded(run.runner.spec(), o, 9);
  {
    torch::serialize::InputArchive archive;
    archive.load_from(saved);
    reloaded.load(archive);
  }
  REQUIRE_FALSE(train_batch(reloaded));
  REQUIRE(train_batch(reloaded));
  REQUIRE(reloaded.replay_size() == 32);
}

TEST_CASE("behaviour_updates_until and model_updates_until end each kind of update",
          "[algos][diagnostics]") {
  // One 4-step episode per batch, so batches end at env steps 4, 8, ..., 20. Two
  // world-model rounds and one behaviour phase per batch earned (0.5 and 0.25 per step).
  // Phases end at step 10: batch 3 earns half a phase (steps 9-10), which never comes due.
  // Rounds end at step 14: batch 4 earns one (steps 13-14), batch 5 none. The real update
  // trains on every batch's episode throughout.
  torch::manual_seed(5);
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.behaviour.starts = 16;
  o.behaviour.real_episodes = 1;
  o.model_updates_per_step = 0.5;
  o.behaviour_updates_per_step = 0.25;
  o.behaviour_updates_until = 10;
  o.model_updates_until = 14;
  CountdownRun run(o, 1);
  // The same run without the two ends: number for number the same up to step 8.
  algos::ModelBasedOptions unending = o;
  unending.behaviour_updates_until = unending.model_updates_until = 0;
  torch::manual_seed(5);
  CountdownRun reference(unending, 1);
  torch::manual_seed(5);
  CountdownRun check(o, 1);
  for (int b = 0; b < 2; ++b) {
    const auto ours = check.train_one_batch(), theirs = reference.train_one_batch();
    REQUIRE(ours.size() == theirs.size());
    for (size_t i = 0; i < ours.size(); ++i)
      for (const auto& [key, value] : theirs[i])
        if (key.rfind("time/", 0) != 0) REQUIRE(ours[i].at(key) == value);
  }
  const std::vector<int> rounds = {2, 2, 2, 1, 0}, phases = {1, 1, 0, 0, 0};
  for (size_t b = 0; b < rounds.size(); ++b) {
    INFO("batch " << b + 1);
    const auto rows = run.train_one_batch();
    REQUIRE(run.env_steps == 4 * static_cast<int64_t>(b + 1));
    const auto count = [&](const char* key) {
      return std::count_if(rows.begin(), rows.end(),
                           [&](const MetricRow& row) { return row.count(key) == 1; });
    };
    REQUIRE(count("time/world_model_ms") == rounds[b]);
    REQUIRE(count("time/behaviour_ms") == phases[b]);
    REQUIRE(count("time/real_ms") == 1);
    REQUIRE(rows.front().count("time/act_ms") == 1);  // acting's cost, past the ends too
  }
}

TEST_CASE("fine_tune sets the real update past the end of imagination", "[algos][diagnostics]") {
  // Batches of one 4-step episode end at steps 4, 8, ..., 20; imagination and the world
  // model end at step 8, so the real updates of batches 3-5 (starting at 8, 12, 16) are
  // fine-tuning ones: half the scheduled learning rate, 2 epochs of one mini-batch, and a KL
  // target too large to stop them (so the row counts their gradient steps).
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.behaviour.starts = 16;
  o.behaviour.real_episodes = 1;
  o.behaviour.ppo.lr_schedule = algos::LrSchedule::linear;
  o.behaviour.ppo.lr_decay_env_steps = 40;
  o.behaviour.ppo.entropy_schedule = algos::EntropySchedule::linear;
  o.behaviour.ppo.entropy_coef = 0.04;
  o.behaviour.ppo.entropy_final = 0.0;
  o.behaviour.ppo.entropy_decay_env_steps = 40;
  o.model_updates_per_step = 0.25;
  o.behaviour_updates_per_step = 0.25;
  o.behaviour_updates_until = o.model_updates_until = 8;
  algos::ModelBasedOptions plain = o;
  o.fine_tune.lr_scale = 0.5;
  o.fine_tune.real_epochs = 2;
  o.fine_tune.real_target_kl = 1e9;
  torch::manual_seed(5);
  CountdownRun run(o, 1);
  torch::manual_seed(5);
  CountdownRun reference(plain, 1);
  for (int b = 1; b <= 5; ++b) {
    INFO("batch " << b);
    const auto ours = run.train_one_batch(), theirs = reference.train_one_batch();
    const auto real = std::find_if(ours.begin(), ours.end(), [](const MetricRow& row) {
      return row.count("time/real_ms") == 1;
    });
    REQUIRE(real != ours.end());
    const double end_steps = 4.0 * b;  // the schedules' step: the batch's end
    // Logged on the real update's row, past the end too, where no phase logs them.
    REQUIRE(real->at("losses/entropy_coef") == Approx(0.04 * (1 - end_steps / 40)).epsilon(1e-12));
    if (b <= 2) {  // before the end: the run without fine_tune, number for number
      REQUIRE(ours.size() == theirs.size());
      for (size_t i = 0; i < ours.size(); ++i)
        for (const auto& [key, value] : theirs[i])
          if (key.rfind("time/", 0) != 0) REQUIRE(ours[i].at(key) == value);
      REQUIRE(real->at("behaviour/actor_lr") ==
              Approx(o.behaviour.lr * (1 - end_steps / 40)).epsilon(1e-12));
      REQUIRE(real->count("real/gradient_steps") == 0);
    } else {
      REQUIRE(real->at("behaviour/actor_lr") ==
              Approx(0.5 * o.behaviour.lr * (1 - end_steps / 40)).epsilon(1e-12));
      REQUIRE(real->at("real/gradient_steps") == 2.0);
      REQUIRE(ours.size() == 1);  // no round or phase past the end
    }
  }
}

TEST_CASE("sequence chunks: offsets cover every step, cuts keep each row's window",
          "[algos][world_model]") {
  std::mt19937_64 rng(5);
  REQUIRE(algos::chunk_offset(4, 20, rng) == 0);  // fits: the whole episode
  REQUIRE(algos::chunk_offset(20, 20, rng) == 0);
  // 10 steps, chunks of 4: offsets 0..6, the last (the chunk ending at the episode's end)
  // with probability 4/10, the others 1/10 each.
  std::vector<int> count(7, 0);
  const int draws = 20000;
  for (int i = 0; i < draws; ++i) ++count[static_cast<size_t>(algos::chunk_offset(10, 4, rng))];
  for (int k = 0; k < 6; ++k)
    REQUIRE(count[static_cast<size_t>(k)] == Approx(0.1 * draws).epsilon(0.06));
  REQUIRE(count[6] == Approx(0.4 * draws).epsilon(0.03));

  auto x = torch::arange(10, torch::kFloat32).view({2, 5, 1});
  auto cut = algos::cut_sequences(x, torch::tensor({0, 2}, torch::kInt64), 3);
  REQUIRE(cut.sizes() == torch::IntArrayRef({2, 3, 1}));
  REQUIRE(torch::equal(cut.view({2, 3}),
                       torch::tensor({0.0f, 1.0f, 2.0f, 7.0f, 8.0f, 9.0f}).view({2, 3})));
  REQUIRE_FALSE(algos::cut_sequences(torch::Tensor(), torch::tensor({0}), 3).defined());
}
