// The diffusion parts of UTOPIA against hand-computed values: the noise schedules,
// the reverse steps, a denoiser that learns a 2-D Gaussian mixture, the purity
// gradient against finite differences, and guided sampling with a hand-set split.
#include <algorithm>
#include <cmath>

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "modules/diffusion_schedule.h"
#include "modules/guidance_model.h"
#include "modules/guided_sampling.h"
#include "modules/unet_mlp_denoiser.h"
#include "utopia/algos/algorithm.h"
#include "utopia/data/episode_batch.h"
#include "utopia/runner/episode_runner.h"
#include "utopia/runner/experiment.h"

using namespace utopia;
using modules::BetaSchedule;
using modules::DiffusionSchedule;

TEST_CASE("cosine and linear schedules match hand-computed alpha_bar", "[modules][diffusion]") {
  // cosine, D = 20: alpha_bar(d) = f(d) / f(0), f(t) = cos^2(((t/20 + 0.008) / 1.008) pi/2),
  // while no beta is capped; beta_20 = min(1 - f(20)/f(19), 0.999) = 0.999.
  DiffusionSchedule cosine(20, BetaSchedule::cosine);
  REQUIRE(cosine.alpha_bar(0) == 1.0);
  REQUIRE(cosine.alpha_bar(1) == Approx(0.992007279).epsilon(1e-8));
  REQUIRE(cosine.alpha_bar(5) == Approx(0.847012161).epsilon(1e-8));
  REQUIRE(cosine.alpha_bar(10) == Approx(0.493843590).epsilon(1e-8));
  REQUIRE(cosine.alpha_bar(19) == Approx(0.006059645).epsilon(1e-6));
  REQUIRE(cosine.beta(20) == Approx(0.999));
  REQUIRE(cosine.alpha_bar(20) == Approx(0.006059645 * 0.001).epsilon(1e-5));
  // linear, D = 20: beta from 1e-4 * 50 = 0.005 to 0.02 * 50 = 1.0 (capped at 0.999).
  DiffusionSchedule linear(20, BetaSchedule::linear);
  REQUIRE(linear.beta(1) == Approx(0.005));
  REQUIRE(linear.beta(2) == Approx(0.005 + 0.995 / 19));
  REQUIRE(linear.beta(20) == Approx(0.999));
  REQUIRE(linear.alpha_bar(2) == Approx(0.995 * (1 - 0.005 - 0.995 / 19)));
  // posterior variance beta_d (1 - ab_{d-1}) / (1 - ab_d): 0 at d = 1.
  REQUIRE(cosine.posterior_variance(1) == 0.0);
  REQUIRE(cosine.posterior_variance(5) ==
          Approx(cosine.beta(5) * (1 - cosine.alpha_bar(4)) / (1 - cosine.alpha_bar(5))));
}

TEST_CASE("reverse steps invert the forward noising given the true noise", "[modules][diffusion]") {
  DiffusionSchedule s(20, BetaSchedule::cosine);
  auto x0 = torch::tensor({{0.5f, -1.25f}, {2.0f, 0.0f}});
  auto eps = torch::tensor({{0.3f, -0.7f}, {1.1f, 0.2f}});
  auto x5 = s.q_sample(x0, torch::full({2}, 5, torch::kInt64), eps);
  REQUIRE(x5[0][0].item<double>() ==
          Approx(std::sqrt(0.847012161) * 0.5 + std::sqrt(1 - 0.847012161) * 0.3).epsilon(1e-6));
  // DDIM from 5 straight to 0 with the true noise recovers x0.
  REQUIRE(torch::allclose(s.ddim_step(x5, eps, 5, 0), x0, 1e-5, 1e-5));
  // The DDPM mean at d = 1 with the true noise is x0 (alpha_bar_0 = 1).
  auto x1 = s.q_sample(x0, torch::full({2}, 1, torch::kInt64), eps);
  REQUIRE(torch::allclose(s.ddpm_mean(x1, eps, 1), x0, 1e-5, 1e-5));
  REQUIRE(DiffusionSchedule::respaced(5, 3) == std::vector<int64_t>{5, 3, 2, 0});
  REQUIRE(DiffusionSchedule::respaced(4, 10) == std::vector<int64_t>{4, 3, 2, 1, 0});
}

TEST_CASE("a small UNet-MLP denoiser learns a 2-D Gaussian mixture", "[modules][diffusion]") {
  // Mixture: 1/2 N((-2, 0), 0.3^2 I) + 1/2 N((2, 1), 0.3^2 I).
  // Mean (0, 0.5); covariance [[0.09 + 4, 1], [1, 0.09 + 0.25]].
  torch::manual_seed(3);
  auto gen = at::make_generator<at::CPUGeneratorImpl>(5);
  DiffusionSchedule s(20, BetaSchedule::cosine);
  modules::UNetMlpOptions o;
  o.data_dim = 2;
  o.widths = {64, 32};
  modules::UNetMlpDenoiser net(o);
  torch::optim::Adam opt(net->parameters(), torch::optim::AdamOptions(2e-3));
  auto centres = torch::tensor({{-2.0f, 0.0f}, {2.0f, 1.0f}});
  auto draw = [&](int64_t n) {
    auto which = torch::randint(0, 2, {n}, gen, torch::kInt64);
    return centres.index_select(0, which) + 0.3 * torch::randn({n, 2}, gen, torch::kFloat32);
  };
  auto none = torch::zeros({0});
  for (int step = 0; step < 3000; ++step) {
    auto x0 = draw(256);
    auto d = torch::randint(1, 21, {256}, gen, torch::kInt64);
    auto eps = torch::randn({256, 2}, gen, torch::kFloat32);
    auto loss = (net->forward(s.q_sample(x0, d, eps), d, none) - eps).pow(2).sum(1).mean();
    opt.zero_grad();
    loss.backward();
    opt.step();
  }
  auto predictor = [&](const torch::Tensor& x, int64_t d) {
    return net->forward(x, torch::full({x.size(0)}, d, torch::kInt64), none);
  };
  auto samples = modules::guided_reverse(
      s, predictor, torch::randn({4000, 2}, gen, torch::kFloat32), 20, torch::zeros({2}), {}, gen);
  auto mean = samples.mean(0);
  auto centred = samples - mean;
  auto cov = centred.t().mm(centred) / 3999.0;
  INFO("mean " << mean << " cov " << cov);
  // Tolerances: the mode weights within 0.5 +- 0.075 (mean x within 0.3), the rest
  // within 0.1 or 10-20% (a 20-step DDPM from pure noise with a 3000-step denoiser).
  REQUIRE(std::abs(mean[0].item<double>() - 0.0) < 0.3);
  REQUIRE(std::abs(mean[1].item<double>() - 0.5) < 0.1);
  REQUIRE(cov[0][0].item<double>() == Approx(4.09).epsilon(0.1));
  REQUIRE(cov[1][1].item<double>() == Approx(0.34).epsilon(0.2));
  REQUIRE(cov[0][1].item<double>() == Approx(1.0).epsilon(0.15));
}

TEST_CASE("the purity gradient matches autograd and finite differences", "[modules][guidance]") {
  auto x = torch::tensor({{0.7, -1.3, 0.2}, {2.0, 0.5, -0.4}}, torch::kFloat64);
  auto w = torch::tensor({0.1, 0.9, 0.5}, torch::kFloat64);
  auto analytic = modules::purity_gradient(x, w);
  auto leaf = x.clone().requires_grad_(true);
  modules::purity_log_prob(leaf, w).sum().backward();
  REQUIRE(torch::allclose(analytic, leaf.grad(), 1e-12, 1e-12));
  const double h = 1e-6;
  for (int64_t r = 0; r < 2; ++r)
    for (int64_t f = 0; f < 3; ++f) {
      auto up = x.clone(), down = x.clone();
      up[r][f] += h;
      down[r][f] -= h;
      const double numeric = (modules::purity_log_prob(up, w)[r].item<double>() -
                              modules::purity_log_prob(down, w)[r].item<double>()) /
                             (2 * h);
      REQUIRE(analytic[r][f].item<double>() == Approx(numeric).epsilon(1e-6));
    }
  // Hand value: -2 * 0.9 * -1.3 = 2.34
  REQUIRE(analytic[0][1].item<double>() == Approx(2.34));
}

TEST_CASE("guided sampling pulls a noise feature to its mean and keeps a task feature",
          "[modules][guidance]") {
  // Data N(0, 100 I): the optimal noise predictor is eps = b x / (a^2 100 + b^2),
  // a = sqrt(ab_d), b = sqrt(1 - ab_d); it barely shrinks, so without guidance the
  // sample stays near its input. Feature 0 is task (w = 0), feature 1 noise (w = 1).
  DiffusionSchedule s(20, BetaSchedule::cosine);
  auto oracle = [&](const torch::Tensor& x, int64_t d) {
    const double ab = s.alpha_bar(d);
    return std::sqrt(1 - ab) * x / (ab * 100.0 + (1 - ab));
  };
  auto x0 = torch::full({2000, 2}, 2.0f);
  auto w = torch::tensor({0.0f, 1.0f});
  for (bool exact : {false, true})
    for (bool ddim : {false, true}) {
      INFO("exact " << exact << " ddim " << ddim);
      auto gen = at::make_generator<at::CPUGeneratorImpl>(9);
      auto start = s.q_sample(x0, torch::full({2000}, 5, torch::kInt64),
                              torch::randn({2000, 2}, gen, torch::kFloat32));
      modules::GuidedSamplingOptions plain, guided;
      plain.ddim = guided.ddim = ddim;
      guided.exact = exact;
      guided.scale = 10.0;
      auto g_plain = gen.clone(), g_guided = gen.clone();
      auto out_plain = modules::guided_reverse(s, oracle, start, 5, w, plain, g_plain).mean(0);
      auto out_guided = modules::guided_reverse(s, oracle, start, 5, w, guided, g_guided).mean(0);
      // The task feature: identical with and without guidance, near its input.
      REQUIRE(out_guided[0].item<double>() == Approx(out_plain[0].item<double>()).margin(1e-5));
      REQUIRE(std::abs(out_guided[0].item<double>() - 2.0) < 0.1);
      // The noise feature: pulled well toward its mean 0.
      REQUIRE(std::abs(out_plain[1].item<double>() - 2.0) < 0.1);
      INFO("noise feature: plain " << out_plain[1].item<double>() << " guided "
                                   << out_guided[1].item<double>());
      REQUIRE(std::abs(out_guided[1].item<double>()) < 0.5 * 2.0);
    }
}

namespace {
// A guidance model of 2 agents, 3 features and 2 actions (weights from seed 5), and a
// batch of 6 random rows (seed 6): 5 real, 2 of them held out.
modules::GuidanceModel small_guidance_model(
    modules::SplitTest test, modules::SplitDrop drop = modules::SplitDrop::scale,
    modules::PredictorDrop predictor_drop = modules::PredictorDrop::none, double drop_floor = 0,
    double predictor_drop_fraction = 1) {
  torch::manual_seed(5);
  modules::GuidanceModelOptions o;
  o.n_agents = 2;
  o.obs_dim = 3;
  o.n_actions = 2;
  o.hidden = 8;
  o.split_test = test;
  o.split_drop = drop;
  o.predictor_drop = predictor_drop;
  o.drop_floor = drop_floor;
  o.predictor_drop_fraction = predictor_drop_fraction;
  return modules::GuidanceModel(o);
}

modules::GuidanceBatch small_guidance_batch() {
  torch::manual_seed(6);
  modules::GuidanceBatch b;
  b.obs = torch::randn({6, 2, 3});
  b.next_obs = torch::randn({6, 2, 3});
  b.joint_action = torch::one_hot(torch::randint(0, 2, {6, 2}), 2).flatten(1).to(torch::kFloat32);
  b.reward = torch::randn({6});
  b.value_target = torch::randn({6});
  b.mask = torch::tensor({1.f, 1.f, 1.f, 1.f, 0.f, 1.f});
  b.held_out = torch::tensor({0.f, 1.f, 0.f, 1.f, 1.f, 0.f});
  return b;
}
}  // namespace

TEST_CASE("the held-out split test trains the predictors on one half, tests on the other",
          "[modules][guidance]") {
  // Split logits of 50 for x: w_x = 1 in float, so dropping a part keeps the observation
  // whole and the split loss is the predictors' own error (held-out) or zero (divergence).
  auto make = [](modules::SplitTest test) {
    modules::GuidanceModel model = small_guidance_model(test);
    torch::NoGradGuard no_grad;
    model->split_parameters()[0].select(2, 0).fill_(50.0);
    return model;
  };
  auto divergence = make(modules::SplitTest::divergence);
  auto held_out = make(modules::SplitTest::held_out);
  modules::GuidanceBatch b = small_guidance_batch();
  const double bottleneck = 1e-2 * 2 * 3;  // beta * sum_f w_x over both agents

  auto on_rows = [&](const torch::Tensor& rows) {
    modules::GuidanceBatch part = b;
    part.mask = rows;
    return divergence->losses(part);
  };
  const auto trained = on_rows(b.mask * (1 - b.held_out));  // rows 0, 2, 5
  const auto tested = on_rows(b.mask * b.held_out);         // rows 1, 3
  const auto l = held_out->losses(b);
  CHECK(l.predictors.item<double>() == Approx(trained.predictors.item<double>()).epsilon(1e-6));
  CHECK(l.bottleneck == Approx(bottleneck));
  CHECK(l.split.item<double>() - l.bottleneck ==
        Approx(tested.predictors.item<double>()).epsilon(1e-5));
  CHECK(l.predictor_rows == 3.0);
  CHECK(l.split_rows == 2.0);
  // The divergence test against itself: nothing changes when nothing is dropped.
  const auto d = divergence->losses(b);
  CHECK(d.split.item<double>() - d.bottleneck == Approx(0.0).margin(1e-6));
  CHECK(d.predictor_rows == 5.0);
  CHECK(d.split_rows == 5.0);

  b.held_out = torch::Tensor();
  REQUIRE_THROWS_WITH(held_out->losses(b), Catch::Contains("needs batch.held_out"));
}

TEST_CASE("the drop test: the predictors' errors with a set dropped, on the split's rows",
          "[modules][guidance]") {
  torch::NoGradGuard no_grad;
  auto divergence = small_guidance_model(modules::SplitTest::divergence);
  auto held_out = small_guidance_model(modules::SplitTest::held_out);  // the same weights
  const modules::GuidanceBatch b = small_guidance_batch();
  const auto ones = torch::ones({3});

  // Nothing dropped, every real row: the predictors' own training losses, to the bit.
  const auto all = divergence->errors_with(b, ones);
  const auto l = divergence->losses(b);
  CHECK(all.transition == l.transition);
  CHECK(all.reward == l.reward);
  CHECK(all.value == l.value);
  CHECK(all.rows == 5.0);

  // Held out: the same errors over the held-out episodes' real rows only (1 and 3).
  modules::GuidanceBatch tested = b;
  tested.mask = b.mask * b.held_out;
  const auto h = held_out->errors_with(b, ones), t = divergence->errors_with(tested, ones);
  CHECK(h.transition == t.transition);
  CHECK(h.reward == t.reward);
  CHECK(h.value == t.value);
  CHECK(h.rows == 2.0);

  // A dropped feature sits at its mean (0 on normalised features), for every agent ([O])
  // or for one ([N, O]).
  modules::GuidanceBatch zeroed = b;
  zeroed.obs = b.obs.clone();
  zeroed.obs.select(2, 1).zero_();
  const auto d = divergence->errors_with(b, torch::tensor({1.f, 0.f, 1.f}));
  const auto z = divergence->errors_with(zeroed, ones);
  CHECK(d.transition == z.transition);
  CHECK(d.reward == z.reward);
  CHECK(d.value == z.value);
  CHECK(d.reward != all.reward);
  zeroed.obs = b.obs.clone();
  zeroed.obs.select(1, 1).select(1, 2).zero_();
  const auto one_agent =
      divergence->errors_with(b, torch::tensor({{1.f, 1.f, 1.f}, {1.f, 1.f, 0.f}}));
  CHECK(one_agent.value == divergence->errors_with(zeroed, ones).value);

  // By hand: an R whose weights are all zero predicts 0, so its error is the mean square of
  // the real rows' rewards.
  for (auto& p : divergence->predictor_parameters()) p.zero_();
  double sum = 0;
  for (int64_t row : {0, 1, 2, 3, 5}) sum += std::pow(b.reward[row].item<double>(), 2);
  CHECK(divergence->errors_with(b, ones).reward == Approx(sum / 5).epsilon(1e-6));

  modules::GuidanceBatch no_halves = b;
  no_halves.held_out = torch::Tensor();
  REQUIRE_THROWS_WITH(held_out->errors_with(no_halves, ones),
                      Catch::Contains("needs batch.held_out"));
}

TEST_CASE("sampled drops: the split's tests see each feature through a concrete gate",
          "[modules][guidance]") {
  auto model = small_guidance_model(modules::SplitTest::held_out, modules::SplitDrop::sample);
  modules::GuidanceBatch b = small_guidance_batch();
  const double beta = 1e-2;
  {
    // w = (0.6, 0.2, 0.2): each test keeps a feature with probability 0.8. At u = 1/2 the
    // gate is sigmoid(logit(0.8) / 0.5) = sigmoid(2 ln 4) = 16 / 17 for every feature.
    torch::NoGradGuard no_grad;
    model->split_parameters()[0].copy_(
        torch::tensor({std::log(0.6f), std::log(0.2f), std::log(0.2f)}).expand({1, 3, 3}));
  }
  b.split_noise = torch::full({6, 2, 3, 2}, 0.5);
  const auto gated = torch::full({3}, 16.0 / 17.0);
  const modules::PredictorErrors e = model->errors_with(b, gated);
  auto l = model->losses(b);
  CHECK(l.split.item<double>() ==
        Approx(e.transition + e.reward + e.value + beta * 0.6 * 6).epsilon(1e-5));

  // Random draws: the y test's gate from w_x + w_z, the z test's from w_x + w_y.
  b.split_noise = torch::rand({6, 2, 3, 2});
  torch::Tensor w_x, w_y, w_z;
  {
    torch::NoGradGuard no_grad;
    model->split_parameters()[0].copy_(torch::randn({1, 3, 3}));
    const auto w = model->agent_weights();  // [N, O, 3]
    w_x = w.select(2, 0), w_y = w.select(2, 1), w_z = w.select(2, 2);
  }
  const auto gate = [](const torch::Tensor& p, const torch::Tensor& u) {
    return torch::sigmoid((torch::log(p / (1 - p)) + torch::log(u / (1 - u))) / 0.5);
  };
  const auto y = model->errors_with(b, gate(w_x + w_z, b.split_noise.select(3, 0)));
  const auto z = model->errors_with(b, gate(w_x + w_y, b.split_noise.select(3, 1)));
  l = model->losses(b);
  CHECK(l.split.item<double>() ==
        Approx(y.transition + z.reward + z.value + beta * w_x.sum().item<double>()).epsilon(1e-5));
  // One draw per row and feature, shared by the agents, is the per-agent draw with the
  // agents' draws equal.
  const auto shared = torch::rand({6, 1, 3, 2});
  b.split_noise = shared;
  const double one_draw = model->losses(b).split.item<double>();
  b.split_noise = shared.expand({6, 2, 3, 2}).contiguous();
  CHECK(model->losses(b).split.item<double>() == one_draw);
  // A drop floor f keeps a feature with probability (1 - f) times its weight.
  auto floored = small_guidance_model(modules::SplitTest::held_out, modules::SplitDrop::sample,
                                      modules::PredictorDrop::none, 0.25);
  {
    torch::NoGradGuard no_grad;
    floored->split_parameters()[0].copy_(model->split_parameters()[0]);
  }
  b.split_noise = shared;
  const auto y_floored = model->errors_with(b, gate(0.75 * (w_x + w_z), shared.select(3, 0)));
  const auto z_floored = model->errors_with(b, gate(0.75 * (w_x + w_y), shared.select(3, 1)));
  CHECK(floored->losses(b).split.item<double>() ==
        Approx(y_floored.transition + z_floored.reward + z_floored.value +
               beta * w_x.sum().item<double>())
            .epsilon(1e-5));
  // The gate carries the split's gradient.
  model->split_parameters()[0].mutable_grad() = torch::Tensor();
  l.split.backward();
  CHECK(model->split_parameters()[0].grad().abs().sum().item<double>() > 0);

  b.split_noise = torch::Tensor();
  REQUIRE_THROWS_WITH(model->losses(b), Catch::Contains("need batch.split_noise"));
  auto config = [](const char* drop) {
    return nlohmann::json{{"env", {{"name", "mmdp"}}},
                          {"algo", {{"name", "utopia"}, {"guidance", {{"split_drop", drop}}}}}};
  };
  REQUIRE(
      runner::parse_experiment(config("sample"), "x").config["algo"]["guidance"]["split_drop"] ==
      "sample");
  REQUIRE_THROWS_WITH(runner::parse_experiment(config("drop"), "x"),
                      Catch::Contains("algo.guidance.split_drop"));
}

TEST_CASE("random contexts: R and V see the kept features, T the whole observation",
          "[modules][guidance]") {
  modules::GuidanceModel model = small_guidance_model(modules::SplitTest::held_out);
  const modules::GuidanceBatch b = small_guidance_batch();
  const auto plain = model->losses(b);

  // Keeping every feature is the plain test, to the bit.
  modules::GuidanceBatch all_kept = b;
  all_kept.predictor_keep = torch::ones({6, 2, 3});
  all_kept.split_keep = torch::ones({6, 2, 3});
  const auto kept = model->losses(all_kept);
  CHECK(kept.predictors.item<double>() == plain.predictors.item<double>());
  CHECK(kept.split.item<double>() == plain.split.item<double>());

  // Dropping: R and V train on obs * keep (their losses are those of the masked batch),
  // T on the whole observation; the split loss is the masked batch's except T's term.
  const auto keep = torch::bernoulli(torch::full({6, 2, 3}, 0.5));
  modules::GuidanceBatch random = b;
  random.predictor_keep = keep;
  random.split_keep = keep;
  modules::GuidanceBatch masked = b;
  masked.obs = b.obs * keep;
  const auto r = model->losses(random), m = model->losses(masked);
  CHECK(r.reward == m.reward);
  CHECK(r.value == m.value);
  CHECK(r.transition == plain.transition);
  CHECK(r.transition != m.transition);
  CHECK(r.bottleneck == plain.bottleneck);

  // The random contexts are tested against the real targets only.
  modules::GuidanceModel divergence = small_guidance_model(modules::SplitTest::divergence);
  REQUIRE_THROWS_WITH(divergence->losses(random), Catch::Contains("need the held-out split test"));
  auto config = [](const char* split_test) {
    return nlohmann::json{
        {"env", {{"name", "mmdp"}}},
        {"algo",
         {{"name", "utopia"},
          {"guidance", {{"split_test", split_test}, {"context_dropout", 0.25}}}}}};
  };
  REQUIRE_NOTHROW(runner::parse_experiment(config("held_out"), "x"));
  REQUIRE_THROWS_WITH(runner::parse_experiment(config("divergence"), "x"),
                      Catch::Contains("algo.guidance.context_dropout: needs guidance.split_test"));
}

TEST_CASE("the split's drops for the predictors: T, R and V train on what the tests keep",
          "[modules][guidance]") {
  auto plain = small_guidance_model(modules::SplitTest::held_out);  // the same weights
  auto dropped = small_guidance_model(modules::SplitTest::held_out, modules::SplitDrop::scale,
                                      modules::PredictorDrop::split);
  modules::GuidanceBatch b = small_guidance_batch();
  torch::Tensor w_x, w_y, w_z;
  {
    torch::NoGradGuard no_grad;
    const auto logits = torch::randn({1, 3, 3});
    plain->split_parameters()[0].copy_(logits);
    dropped->split_parameters()[0].copy_(logits);
    const auto w = plain->agent_weights();  // [N, O, 3]
    w_x = w.select(2, 0), w_y = w.select(2, 1), w_z = w.select(2, 2);
  }
  // One draw per row and feature for both agents; T keeps a feature where its draw is
  // below w_x + w_z, R and V where theirs is below w_x + w_y.
  b.predictor_noise = torch::rand({6, 1, 3, 2});
  const auto keep_t = b.predictor_noise.select(3, 0).lt(w_x + w_z).to(torch::kFloat32);
  const auto keep_rv = b.predictor_noise.select(3, 1).lt(w_x + w_y).to(torch::kFloat32);
  REQUIRE(keep_t.min().item<float>() == 0);  // the draws drop something in both
  REQUIRE(keep_rv.min().item<float>() == 0);
  // A model's predictors train on what the plain model's do on hand-masked batches; the
  // split's logits are copied from the plain model first.
  const auto check_trains_on = [&](modules::GuidanceModel& model, const torch::Tensor& t_keep,
                                   const torch::Tensor& rv_keep) {
    {
      torch::NoGradGuard no_grad;
      model->split_parameters()[0].copy_(plain->split_parameters()[0]);
    }
    modules::GuidanceBatch t_batch = b, rv_batch = b;
    t_batch.obs = b.obs * t_keep;
    rv_batch.obs = b.obs * rv_keep;
    const auto l = model->losses(b);
    CHECK(l.transition == plain->losses(t_batch).transition);
    CHECK(l.reward == plain->losses(rv_batch).reward);
    CHECK(l.value == plain->losses(rv_batch).value);
    return l;
  };
  const auto l = check_trains_on(dropped, keep_t, keep_rv);
  CHECK(l.reward != plain->losses(b).reward);
  // The split's tests are untouched.
  CHECK(l.split.item<double>() == plain->losses(b).split.item<double>());

  // A drop floor f: T keeps a feature below (1 - f)(w_x + w_z), R and V below (1 - f)(w_x + w_y).
  auto floored = small_guidance_model(modules::SplitTest::held_out, modules::SplitDrop::scale,
                                      modules::PredictorDrop::split, 0.5);
  check_trains_on(floored, b.predictor_noise.select(3, 0).lt(0.5 * (w_x + w_z)).to(torch::kFloat32),
                  b.predictor_noise.select(3, 1).lt(0.5 * (w_x + w_y)).to(torch::kFloat32));

  // A fraction q of the split's drop probability: T keeps a feature below
  // 1 - q (1 - (w_x + w_z)), R and V below 1 - q (1 - (w_x + w_y)).
  auto rarer = small_guidance_model(modules::SplitTest::held_out, modules::SplitDrop::scale,
                                    modules::PredictorDrop::split, 0, 0.25);
  const auto rarer_keep_t =
      b.predictor_noise.select(3, 0).lt(1 - 0.25 * (1 - (w_x + w_z))).to(torch::kFloat32);
  const auto rarer_keep_rv =
      b.predictor_noise.select(3, 1).lt(1 - 0.25 * (1 - (w_x + w_y))).to(torch::kFloat32);
  REQUIRE(rarer_keep_t.sum().item<float>() > keep_t.sum().item<float>());  // fewer drops
  check_trains_on(rarer, rarer_keep_t, rarer_keep_rv);

  b.predictor_noise = torch::Tensor();
  REQUIRE_THROWS_WITH(dropped->losses(b), Catch::Contains("need batch.predictor_noise"));
  auto config = [](const char* split_test, double context_dropout) {
    return nlohmann::json{{"env", {{"name", "mmdp"}}},
                          {"algo",
                           {{"name", "utopia"},
                            {"guidance",
                             {{"split_test", split_test},
                              {"predictor_drop", "split"},
                              {"context_dropout", context_dropout}}}}}};
  };
  REQUIRE(runner::parse_experiment(config("held_out", 0), "x")
              .config["algo"]["guidance"]["predictor_drop"] == "split");
  REQUIRE_THROWS_WITH(runner::parse_experiment(config("divergence", 0), "x"),
                      Catch::Contains("algo.guidance.predictor_drop: needs guidance.split_test"));
  REQUIRE_THROWS_WITH(runner::parse_experiment(config("held_out", 0.25), "x"),
                      Catch::Contains("algo.guidance.predictor_drop: cannot be combined"));
  const nlohmann::json floor_alone = {
      {"env", {{"name", "mmdp"}}},
      {"algo", {{"name", "utopia"}, {"guidance", {{"drop_floor", 0.1}}}}}};
  REQUIRE_THROWS_WITH(runner::parse_experiment(floor_alone, "x"),
                      Catch::Contains("algo.guidance.drop_floor: needs guidance.split_drop"));
  const nlohmann::json fraction_alone = {
      {"env", {{"name", "mmdp"}}},
      {"algo", {{"name", "utopia"}, {"guidance", {{"predictor_drop_fraction", 0.5}}}}}};
  REQUIRE_THROWS_WITH(
      runner::parse_experiment(fraction_alone, "x"),
      Catch::Contains("algo.guidance.predictor_drop_fraction: needs guidance.predictor_drop"));
}

TEST_CASE("a tied split: one decision per entity, its gradient the sum of its features'",
          "[modules][guidance]") {
  // Features 0 and 1 share a split, feature 2 has its own. The untied model is given the
  // same logits feature by feature; with the same predictors (seed 5) both see the same
  // weights, so their losses agree to the bit and the tie's gradient is the sum of its
  // features' gradients.
  auto tied_options = [] {
    modules::GuidanceModelOptions o;
    o.n_agents = 2;
    o.obs_dim = 3;
    o.n_actions = 2;
    o.hidden = 8;
    o.split_test = modules::SplitTest::held_out;
    o.feature_tie = {0, 0, 1};
    return o;
  };
  torch::manual_seed(5);
  modules::GuidanceModel tied(tied_options());
  modules::GuidanceModel untied = small_guidance_model(modules::SplitTest::held_out);
  REQUIRE(tied->split_parameters()[0].sizes() == torch::IntArrayRef({2, 2, 3}));
  REQUIRE(untied->split_parameters()[0].sizes() == torch::IntArrayRef({2, 3, 3}));
  {
    torch::NoGradGuard no_grad;
    torch::manual_seed(7);
    tied->split_parameters()[0].copy_(torch::randn({2, 2, 3}));
    untied->split_parameters()[0].copy_(
        tied->split_parameters()[0].index_select(1, torch::tensor({0, 0, 1})));
  }
  const auto w = tied->agent_weights();
  REQUIRE(w.sizes() == torch::IntArrayRef({2, 3, 3}));
  CHECK(torch::equal(w.select(1, 0), w.select(1, 1)));
  CHECK(torch::equal(w, untied->agent_weights()));

  const modules::GuidanceBatch b = small_guidance_batch();
  const auto lt = tied->losses(b), lu = untied->losses(b);
  CHECK(lt.split.item<double>() == lu.split.item<double>());
  CHECK(lt.predictors.item<double>() == lu.predictors.item<double>());
  lt.split.backward();
  lu.split.backward();
  const auto gt = tied->split_parameters()[0].grad(), gu = untied->split_parameters()[0].grad();
  CHECK(torch::allclose(gt.select(1, 0), gu.select(1, 0) + gu.select(1, 1), 1e-5, 1e-7));
  CHECK(torch::equal(gt.select(1, 1), gu.select(1, 2)));

  auto wrong = tied_options();
  wrong.feature_tie = {0, 0};
  REQUIRE_THROWS_WITH(modules::GuidanceModel(wrong), Catch::Contains("one entry per feature"));
  wrong.feature_tie = {0, 2, 2};
  REQUIRE_THROWS_WITH(modules::GuidanceModel(wrong),
                      Catch::Contains("leaves a split index unused"));
  wrong.feature_tie = {-5, -5, -5};
  REQUIRE_THROWS_WITH(modules::GuidanceModel(wrong), Catch::Contains("negative index"));

  auto config = [](const char* tying) {
    return nlohmann::json{{"env", {{"name", "mmdp"}}},
                          {"algo", {{"name", "utopia"}, {"guidance", {{"split_tying", tying}}}}}};
  };
  REQUIRE_NOTHROW(runner::parse_experiment(config("entity"), "x"));
  REQUIRE_THROWS_WITH(runner::parse_experiment(config("unit"), "x"),
                      Catch::Contains("algo.guidance.split_tying"));
}

namespace {
struct SplitOutcome {
  double noise_x_max = 0, task_x_mean = 0;
  torch::Tensor w_x;  // [N, O]
};

// Random-policy episodes of mmdp (-1, 20) with 4 distractors per agent, then 6000 split
// steps (Adam 1e-3 predictors, 1e-2 split, as the design's prototype). The held-out test's
// rows are the odd episodes.
SplitOutcome train_split_on_mmdp(int rounds, modules::SplitTest test) {
  torch::manual_seed(1);
  auto x = runner::parse_experiment({{"env",
                                      {{"name", "mmdp"},
                                       {"goal_reward", 20},
                                       {"wrappers", {{{"name", "distractors"}, {"k", 4}}}}}},
                                     {"algo", {{"name", "random"}}},
                                     {"train", {{"env_steps", 0}}}},
                                    "split");
  const auto spec = x.make_env()->spec();
  auto policy = x.make_algorithm(spec, 3);
  const int64_t e = 40;
  runner::EpisodeRunner runner(x.make_env, static_cast<int>(e), 7);
  const int64_t n = spec.n_agents, o = spec.obs_dim, a = spec.n_actions, limit = spec.episode_limit;
  std::vector<torch::Tensor> obs, next, act, rew, ret, odd;
  data::EpisodeBatch batch;
  for (int round = 0; round < rounds; ++round) {
    runner.run(*policy, 0, true, &batch);
    auto ob = torch::from_blob(batch.obs.data(), {e, limit + 1, n, o}).clone();
    auto ac = torch::from_blob(batch.actions.data(), {e, limit, n}, torch::kInt64).clone();
    auto r = torch::from_blob(batch.reward.data(), {e, limit}).clone();
    auto filled = torch::from_blob(batch.filled.data(), {e, limit}).clone();
    auto g = torch::zeros({e, limit});
    auto running = torch::zeros({e});
    for (int64_t t = limit - 1; t >= 0; --t) {
      running = r.select(1, t) + 0.99 * running * filled.select(1, t);
      g.select(1, t).copy_(running);
    }
    auto odd_episode = (torch::arange(e) % 2).to(torch::kFloat32).unsqueeze(1).expand({e, limit});
    auto rows = filled.flatten().nonzero().squeeze(1);
    obs.push_back(ob.slice(1, 0, limit).flatten(0, 1).index_select(0, rows));
    next.push_back(ob.slice(1, 1).flatten(0, 1).index_select(0, rows));
    act.push_back(
        torch::one_hot(ac.flatten(0, 1).index_select(0, rows), a).flatten(1).to(torch::kFloat32));
    rew.push_back(r.flatten().index_select(0, rows));
    ret.push_back(g.flatten().index_select(0, rows));
    odd.push_back(odd_episode.flatten().index_select(0, rows));
  }
  auto all_obs = torch::cat(obs), all_next = torch::cat(next), all_act = torch::cat(act);
  auto all_rew = torch::cat(rew), all_ret = torch::cat(ret), all_odd = torch::cat(odd);
  auto mean = all_obs.mean(0), std = all_obs.std(0).clamp_min(0.01);
  auto norm = [&](const torch::Tensor& t) { return (t - mean) / std; };
  modules::GuidanceModelOptions go;
  go.n_agents = n;
  go.obs_dim = o;
  go.n_actions = a;
  go.hidden = 64;
  go.split_test = test;
  modules::GuidanceModel model(go);
  torch::optim::Adam predictors(model->predictor_parameters(), torch::optim::AdamOptions(1e-3));
  torch::optim::Adam split(model->split_parameters(), torch::optim::AdamOptions(1e-2));
  auto gen = at::make_generator<at::CPUGeneratorImpl>(2);
  const int64_t rows = all_obs.size(0);
  for (int step = 0; step < 6000; ++step) {
    auto idx = torch::randint(0, rows, {256}, gen, torch::kInt64);
    modules::GuidanceBatch b;
    b.obs = norm(all_obs.index_select(0, idx));
    b.joint_action = all_act.index_select(0, idx);
    b.next_obs = norm(all_next.index_select(0, idx));
    b.reward = all_rew.index_select(0, idx) / all_rew.pow(2).mean().sqrt();
    b.value_target = all_ret.index_select(0, idx) / all_ret.pow(2).mean().sqrt();
    b.mask = torch::ones({256});
    b.held_out = all_odd.index_select(0, idx);
    auto losses = model->losses(b);
    split.zero_grad();
    losses.split.backward();
    predictors.zero_grad();
    losses.predictors.backward();
    split.step();
    predictors.step();
  }
  SplitOutcome out;
  out.w_x = model->agent_weights().select(2, 0).detach();
  std::vector<int64_t> noise(spec.noise_obs_features.begin(), spec.noise_obs_features.end()), task;
  for (int64_t f = 0; f < o; ++f)
    if (std::find(noise.begin(), noise.end(), f) == noise.end()) task.push_back(f);
  out.noise_x_max = out.w_x.index_select(1, torch::tensor(noise)).max().item<double>();
  out.task_x_mean = out.w_x.index_select(1, torch::tensor(task)).mean().item<double>();
  return out;
}
}  // namespace

TEST_CASE("the learned split moves mmdp's AR(1) distractors out of x and keeps the task",
          "[algos][guidance][learning]") {
  // 1600 episodes. With 800 the predictors overfit to the distractors and the divergence
  // test keeps them (the largest distractor w_x 0.70): it needs data.
  const SplitOutcome split = train_split_on_mmdp(40, modules::SplitTest::divergence);
  INFO("w_x " << split.w_x);
  REQUIRE(split.noise_x_max < 0.1);
  REQUIRE(split.task_x_mean > 0.3);
}

TEST_CASE("the held-out split test separates mmdp's distractors from half the data",
          "[algos][guidance][learning]") {
  // 800 episodes, where the divergence test keeps the distractors (w_x up to 0.70): a
  // predictor that has fitted them on its own episodes does worse with them on the others.
  const SplitOutcome split = train_split_on_mmdp(20, modules::SplitTest::held_out);
  INFO("w_x " << split.w_x);
  REQUIRE(split.noise_x_max < 0.1);
  REQUIRE(split.task_x_mean > 0.3);
}
