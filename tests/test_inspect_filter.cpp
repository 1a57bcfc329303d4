// `utopia inspect-filter`'s report on cases whose sensitivities follow in closed form.
//
// With the denoiser's output layer zeroed (predicted noise 0) and d* = 2, the purifier is
// linear in its input: x_2 = sqrt(ab_2) x0 + sqrt(1 - ab_2) eps, the guided step at d = 2
// gives mean = x_2 / sqrt(alpha_2) times g = 1 / (1 + 2 s var_2 nw) (exact step) or
// g = 1 - 2 s var_2 nw (first order), plus sqrt(var_2) z, and d = 1 (variance 0, unguided)
// divides by sqrt(alpha_1). The same sampling noise in both passes cancels, so a change of
// the input comes out scaled by c g with c = sqrt(ab_2) / sqrt(alpha_1 alpha_2) (1 up to
// rounding): the relative sensitivity of a feature is c g(nw) of its split,
// nw = w_y + w_z (nw^p with the purity power p). At d* = 1 it is c = sqrt(ab_1) /
// sqrt(alpha_1), whatever the scale.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "env_test_util.h"
#include "envs/env.h"
#include "model_based_test_util.h"
#include "modules/diffusion_schedule.h"
#include "utopia/algos/model_based/model_based.h"
#include "utopia/algos/scripted/scripted.h"
#include "utopia/core/errors.h"
#include "utopia/runner/episode_runner.h"
#include "utopia/runner/inspect_filter.h"

using namespace utopia;

namespace {

const char* const kNoisyMmdp = R"({"name": "mmdp", "wrappers": [{"name": "distractors", "k": 2}]})";

algos::ModelBasedOptions small_options(algos::PurifierKind purifier) {
  algos::ModelBasedOptions o = test::small_model_based_options(16);
  o.purifier = purifier;
  return o;
}

// An untrained learner whose replay holds 6 episodes of noisy mmdp.
struct FilledLearner {
  explicit FilledLearner(const algos::ModelBasedOptions& options)
      : runner(test::env_maker(kNoisyMmdp), 1, 7), learner(runner.spec(), options, 7) {
    int64_t env_steps = 0;
    for (int episode = 0; episode < 6; ++episode) {
      data::EpisodeBatch batch;
      env_steps += runner.run(learner, env_steps, true, &batch).env_steps;
      learner.observe(batch);
    }
  }
  torch::nn::Module& module(const std::string& name) {
    for (auto& [n, m] : learner.purifier().modules())
      if (n == name) return *m;
    FAIL("the purifier has no module " << name);
    throw std::logic_error("unreachable");
  }
  runner::EpisodeRunner runner;
  algos::ModelBased learner;
};

double softmax_first(double a, double b, double c) {
  return std::exp(a) / (std::exp(a) + std::exp(b) + std::exp(c));
}

}  // namespace

TEST_CASE("inspect-filter: with a zero denoiser each feature keeps its split's shrink factor",
          "[runner][inspect_filter]") {
  const bool exact = GENERATE(true, false);
  INFO((exact ? "exact" : "first-order") << " step");
  torch::manual_seed(5);
  FilledLearner run(small_options(algos::PurifierKind::guided_diffusion));
  const envs::EnvSpec& spec = run.runner.spec();
  {
    torch::NoGradGuard no_grad;
    auto denoiser = run.module("denoiser").named_parameters();
    denoiser["out.weight"].zero_();
    denoiser["out.bias"].zero_();
    // Task features (x, y, z) logits (2, 0, 0); the distractors' (-1, 0, 1).
    auto logits = run.module("guidance").named_parameters()["split_logits"];
    REQUIRE(logits.size(1) == spec.obs_dim);
    logits.select(2, 0).fill_(2.0);
    logits.select(2, 1).zero_();
    logits.select(2, 2).zero_();
    for (int f : spec.noise_obs_features) {  // of every agent type (mmdp has one per agent)
      logits.select(1, f).select(1, 0).fill_(-1.0);
      logits.select(1, f).select(1, 2).fill_(1.0);
    }
  }
  const double nw_task = 1.0 - softmax_first(2, 0, 0), nw_noise = 1.0 - softmax_first(-1, 0, 1);
  const double s = 20.0;  // shrinks the distractors by about a fifth
  const modules::DiffusionSchedule schedule(20, modules::BetaSchedule::cosine);
  const double v2 = schedule.posterior_variance(2);
  const double a1 = 1.0 - schedule.beta(1), a2 = 1.0 - schedule.beta(2);
  const double c1 = std::sqrt(schedule.alpha_bar(1)) / std::sqrt(a1);
  const double c2 = std::sqrt(schedule.alpha_bar(2)) / std::sqrt(a1 * a2);
  const auto shrink = [&](double nw) {
    return exact ? 1.0 / (1.0 + 2.0 * s * v2 * nw) : 1.0 - 2.0 * s * v2 * nw;
  };
  INFO("var_2 " << v2 << ", nw task " << nw_task << ", distractor " << nw_noise);

  runner::InspectFilterOptions o;
  o.purify_from = {1, 2};
  o.scales = {0.0, s};
  o.purity_powers = {1.0, 2.0};  // the purity weight of a feature is then nw or nw^2
  o.step = exact ? "exact" : "first_order";
  const nlohmann::json report = runner::inspect_filter(run.learner, spec, o);

  // The groups: mmdp's own 11 features, then the wrapper's 2.
  REQUIRE(report["purifier"] == "guided_diffusion");
  REQUIRE(report["features"].size() == static_cast<size_t>(spec.obs_dim));
  REQUIRE(report["features"][0] == spec.obs_features[0]);
  REQUIRE(report["groups"].size() == 2);
  REQUIRE(report["groups"][0]["name"] == "task");
  REQUIRE(report["groups"][1]["name"] == "distractor");
  REQUIRE(report["groups"][1]["features"] == nlohmann::json(spec.noise_obs_features));
  REQUIRE(report["split"][spec.obs_features[0]][0].get<double>() ==
          Approx(softmax_first(2, 0, 0)).epsilon(1e-6));

  // Sweep order: purify_from outer, then scale, power inner.
  REQUIRE(report["sweep"].size() == 8);
  struct Expected {
    int64_t from;
    double scale, power, task, noise;
  };
  const auto guided = [&](double power) {
    return Expected{2, s, power, c2 * shrink(std::pow(nw_task, power)),
                    c2 * shrink(std::pow(nw_noise, power))};
  };
  const std::vector<Expected> expected = {
      {1, 0.0, 1.0, c1, c1}, {1, 0.0, 2.0, c1, c1}, {1, s, 1.0, c1, c1}, {1, s, 2.0, c1, c1},
      {2, 0.0, 1.0, c2, c2}, {2, 0.0, 2.0, c2, c2}, guided(1.0),         guided(2.0)};
  for (size_t k = 0; k < expected.size(); ++k) {
    const nlohmann::json& entry = report["sweep"][k];
    const Expected& e = expected[k];
    INFO("purify_from " << e.from << ", scale " << e.scale << ", power " << e.power);
    REQUIRE(entry["purify_from"] == e.from);
    REQUIRE(entry["scale"].get<double>() == e.scale);
    REQUIRE(entry["purity_power"].get<double>() == e.power);
    REQUIRE(entry["step"] == (exact ? "exact" : "first_order"));
    REQUIRE(entry["sensitivity"]["task"].get<double>() == Approx(e.task).epsilon(1e-4));
    REQUIRE(entry["sensitivity"]["distractor"].get<double>() == Approx(e.noise).epsilon(1e-4));
    int measured = 0;
    for (int64_t f = 0; f < spec.obs_dim; ++f) {
      const std::string& name = spec.obs_features[static_cast<size_t>(f)];
      const nlohmann::json& value = entry["feature_sensitivity"].at(name);
      if (value.is_null()) continue;  // a feature these episodes never vary
      ++measured;
      const bool noise = std::find(spec.noise_obs_features.begin(), spec.noise_obs_features.end(),
                                   f) != spec.noise_obs_features.end();
      INFO(name);
      REQUIRE(value.get<double>() == Approx(noise ? e.noise : e.task).epsilon(1e-4));
    }
    // The distractors and the time feature vary in every episode.
    REQUIRE(measured >= 3);
    REQUIRE_FALSE(entry["feature_sensitivity"]["distractor0"].is_null());
    REQUIRE_FALSE(entry["feature_sensitivity"]["time"].is_null());
  }
  // The guidance is what separates the groups here: at scale s the distractors keep less.
  REQUIRE(report["sweep"][6]["sensitivity"]["distractor"].get<double>() <
          report["sweep"][6]["sensitivity"]["task"].get<double>() - 0.1);
  // The power spares the task features (nw 0.21) far more than the distractors (nw 0.91).
  REQUIRE(report["sweep"][7]["sensitivity"]["task"].get<double>() >
          report["sweep"][6]["sensitivity"]["task"].get<double>());
}

TEST_CASE("inspect-filter: Dreamer-MA's identity purifier keeps every feature whole",
          "[runner][inspect_filter]") {
  torch::manual_seed(6);
  FilledLearner run(small_options(algos::PurifierKind::shared_encoder));
  const nlohmann::json report =
      runner::inspect_filter(run.learner, run.runner.spec(), runner::InspectFilterOptions{});
  REQUIRE(report["purifier"] == "shared_encoder");
  REQUIRE_FALSE(report.contains("split"));
  REQUIRE(report["sweep"].size() == 1);
  const nlohmann::json& entry = report["sweep"][0];
  REQUIRE(entry["sensitivity"]["task"].get<double>() == 1.0);
  REQUIRE(entry["sensitivity"]["distractor"].get<double>() == 1.0);
  for (const auto& value : entry["feature_sensitivity"])
    if (!value.is_null()) REQUIRE(value.get<double>() == 1.0);
}

TEST_CASE("inspect-filter refuses what it cannot inspect", "[runner][inspect_filter]") {
  torch::manual_seed(7);
  const envs::EnvSpec spec = test::make(kNoisyMmdp)->spec();
  algos::RandomPolicy random(spec, 1);
  REQUIRE_THROWS_WITH(runner::inspect_filter(random, spec, {}),
                      Catch::Contains("needs a model-based run"));
  algos::ModelBased empty(spec, small_options(algos::PurifierKind::guided_diffusion), 1);
  REQUIRE_THROWS_WITH(runner::inspect_filter(empty, spec, {}),
                      Catch::Contains("replay buffer is empty"));
  FilledLearner run(small_options(algos::PurifierKind::guided_diffusion));
  for (int64_t from : {0, 21}) {
    runner::InspectFilterOptions o;
    o.purify_from = {from};
    REQUIRE_THROWS_AS(runner::inspect_filter(run.learner, spec, o), UserError);
    REQUIRE_THROWS_WITH(
        runner::inspect_filter(run.learner, spec, o),
        Catch::Contains("--purify-from must be in 1..20, got " + std::to_string(from)));
  }
  runner::InspectFilterOptions below_one;
  below_one.purity_powers = {0.5};
  REQUIRE_THROWS_WITH(runner::inspect_filter(run.learner, spec, below_one),
                      Catch::Contains("--purity-power must be in 1..64, got 0.5"));
}

TEST_CASE("guidance.split_tying entity: the learner's split has one decision per entity",
          "[runner][inspect_filter][guidance]") {
  // Noisy mmdp's entities: own_at_*, mate_at_*, time, distractor0, distractor1.
  algos::ModelBasedOptions o = small_options(algos::PurifierKind::guided_diffusion);
  o.guidance.split_tying = algos::SplitTying::entity;
  torch::manual_seed(5);
  FilledLearner run(o);
  const envs::EnvSpec& spec = run.runner.spec();
  const std::vector<int64_t> entity = envs::obs_feature_entities(spec);
  auto logits = run.module("guidance").named_parameters()["split_logits"];
  REQUIRE(logits.size(1) == 5);
  {
    torch::NoGradGuard no_grad;
    logits.copy_(torch::randn(logits.sizes()));
  }
  const torch::Tensor w = run.learner.purifier().split_weights();  // [N, O, 3]
  REQUIRE(w.size(1) == spec.obs_dim);
  // Every feature has the weights of its entity's first feature.
  std::vector<int64_t> first_of_entity(static_cast<size_t>(spec.obs_dim), -1);
  for (int64_t f = 0; f < spec.obs_dim; ++f) {
    int64_t& first = first_of_entity[static_cast<size_t>(entity[static_cast<size_t>(f)])];
    if (first < 0) first = f;
    CHECK(torch::equal(w.select(1, f), w.select(1, first)));
  }
  CHECK_FALSE(torch::equal(w.select(1, 0), w.select(1, spec.obs_dim - 1)));
}
