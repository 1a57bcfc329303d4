#include "utopia/algos/model_based/model_based_options.h"

#include "utopia/core/config.h"
#include "utopia/core/errors.h"

namespace utopia::algos {

namespace {

const std::vector<std::pair<std::string, PurifierKind>>& purifier_names() {
  static const std::vector<std::pair<std::string, PurifierKind>> names = {
      {"guided_diffusion", PurifierKind::guided_diffusion},
      {"diffusion", PurifierKind::diffusion},
      {"vae_shared", PurifierKind::vae_shared},
      {"shared_encoder", PurifierKind::shared_encoder},
      {"identity", PurifierKind::identity}};
  return names;
}

}  // namespace

const char* to_string(PurifierKind kind) {
  for (const auto& [name, value] : purifier_names())
    if (value == kind) return name.c_str();
  return "?";
}

ModelBasedOptions parse_model_based_options(ConfigReader& c, const std::string& name) {
  ModelBasedOptions o;
  if (name == "dreamer_ma") o.purifier = PurifierKind::shared_encoder;
  o.purifier = c.enum_choice("purifier", o.purifier, purifier_names());
  if (o.purifier == PurifierKind::diffusion) o.guidance.scale = 0.0;
  o.prefill_steps = c.integer("prefill_steps", o.prefill_steps, 0);
  o.model_updates_per_step = c.real("model_updates_per_step", o.model_updates_per_step, 0.0, 1e4);
  o.behaviour_updates_per_step =
      c.real("behaviour_updates_per_step", o.behaviour_updates_per_step, 0.0, 1e4);
  o.behaviour_updates_until = c.integer("behaviour_updates_until", o.behaviour_updates_until, 0);
  o.model_updates_until = c.integer("model_updates_until", o.model_updates_until, 0);
  // Behaviour phases run between world-model rounds, so they cannot outlast them.
  if (o.model_updates_until > 0 &&
      (o.behaviour_updates_until == 0 || o.behaviour_updates_until > o.model_updates_until))
    throw ConfigError(c.key_path("behaviour_updates_until") +
                      ": must be set, and at most model_updates_until (" +
                      std::to_string(o.model_updates_until) + "), when model_updates_until is");
  o.replay_episodes = c.integer("replay_episodes", o.replay_episodes, 1);
  o.return_gamma = c.real("return_gamma", o.return_gamma, 0.0, 1.0);
  o.vae_latent = c.integer("vae_latent", o.vae_latent, 1, 4096);
  o.vae_beta = c.real("vae_beta", o.vae_beta, 0.0);
  o.vae_lr = c.real("vae_lr", o.vae_lr, 1e-8, 1.0);

  auto d = c.section("diffusion");
  o.diffusion.steps = d.integer("steps", o.diffusion.steps, 1, 10000);
  o.diffusion.schedule = d.enum_choice(
      "schedule", o.diffusion.schedule,
      {{"cosine", modules::BetaSchedule::cosine}, {"linear", modules::BetaSchedule::linear}});
  o.diffusion.purify_from = d.integer("purify_from", o.diffusion.purify_from, 1, 10000);
  if (o.diffusion.purify_from > o.diffusion.steps)
    throw ConfigError(d.key_path("purify_from") + ": must be at most diffusion.steps (" +
                      std::to_string(o.diffusion.steps) + "), got " +
                      std::to_string(o.diffusion.purify_from));
  o.diffusion.sampler =
      d.enum_choice("sampler", o.diffusion.sampler,
                    {{"ddpm", DiffusionSampler::ddpm}, {"ddim", DiffusionSampler::ddim}});
  o.diffusion.ddim_steps = d.integer("ddim_steps", o.diffusion.ddim_steps, 1, 10000);
  const int64_t width0 = d.integer("width", o.diffusion.widths[0], 2, 4096);
  const int64_t depth = d.integer("depth", static_cast<int64_t>(o.diffusion.widths.size()), 1, 6);
  o.diffusion.widths.clear();
  for (int64_t i = 0, w = width0; i < depth; ++i, w = std::max<int64_t>(8, w / 2))
    o.diffusion.widths.push_back(w);
  o.diffusion.condition_on_global = d.flag("condition_on_global", o.diffusion.condition_on_global);
  o.diffusion.lr = d.real("lr", o.diffusion.lr, 1e-8, 1.0);
  o.diffusion.batch_rows = d.integer("batch_rows", o.diffusion.batch_rows, 1);

  auto g = c.section("guidance");
  o.guidance.scale = g.real("scale", o.guidance.scale, 0.0, 1e6);
  o.guidance.step =
      g.enum_choice("step", o.guidance.step,
                    {{"first_order", GuidanceStep::first_order}, {"exact", GuidanceStep::exact}});
  o.guidance.beta = g.real("beta", o.guidance.beta, 0.0);
  o.guidance.purity_power = g.real("purity_power", o.guidance.purity_power, 1.0, kMaxPurityPower);
  o.guidance.hidden = g.integer("hidden", o.guidance.hidden, 1, 4096);
  o.guidance.lr = g.real("lr", o.guidance.lr, 1e-8, 1.0);
  o.guidance.split_lr = g.real("split_lr", o.guidance.split_lr, 1e-8, 10.0);
  o.guidance.split_warmup = g.integer("split_warmup", o.guidance.split_warmup, 0);
  o.guidance.split_test = g.enum_choice(
      "split_test", o.guidance.split_test,
      {{"divergence", modules::SplitTest::divergence}, {"held_out", modules::SplitTest::held_out}});
  o.guidance.split_tying =
      g.enum_choice("split_tying", o.guidance.split_tying,
                    {{"feature", SplitTying::feature}, {"entity", SplitTying::entity}});
  o.guidance.context_dropout = g.real("context_dropout", o.guidance.context_dropout, 0.0, 0.95);
  o.guidance.split_drop =
      g.enum_choice("split_drop", o.guidance.split_drop,
                    {{"scale", modules::SplitDrop::scale}, {"sample", modules::SplitDrop::sample}});
  o.guidance.gate_temperature = g.real("gate_temperature", o.guidance.gate_temperature, 0.01, 10.0);
  if (o.guidance.context_dropout > 0 && o.guidance.split_test != modules::SplitTest::held_out)
    throw ConfigError(g.key_path("context_dropout") +
                      ": needs guidance.split_test \"held_out\" (the random contexts are "
                      "tested against the real rewards and returns)");
  o.guidance.predictor_drop = g.enum_choice(
      "predictor_drop", o.guidance.predictor_drop,
      {{"none", modules::PredictorDrop::none}, {"split", modules::PredictorDrop::split}});
  if (o.guidance.predictor_drop != modules::PredictorDrop::none) {
    if (o.guidance.split_test != modules::SplitTest::held_out)
      throw ConfigError(g.key_path("predictor_drop") +
                        ": needs guidance.split_test \"held_out\" (the predictors no longer "
                        "give the full-observation outputs the divergence test compares with)");
    if (o.guidance.context_dropout > 0)
      throw ConfigError(g.key_path("predictor_drop") +
                        ": cannot be combined with guidance.context_dropout (both choose what "
                        "the predictors train on)");
  }
  o.guidance.drop_floor = g.real("drop_floor", o.guidance.drop_floor, 0.0, 0.9);
  if (o.guidance.drop_floor > 0 && o.guidance.split_drop != modules::SplitDrop::sample &&
      o.guidance.predictor_drop == modules::PredictorDrop::none)
    throw ConfigError(g.key_path("drop_floor") +
                      ": needs guidance.split_drop \"sample\" or guidance.predictor_drop "
                      "\"split\" (it bounds sampled drops)");
  o.guidance.predictor_drop_fraction =
      g.real("predictor_drop_fraction", o.guidance.predictor_drop_fraction, 0.01, 1.0);
  if (o.guidance.predictor_drop_fraction != 1.0 &&
      o.guidance.predictor_drop == modules::PredictorDrop::none)
    throw ConfigError(g.key_path("predictor_drop_fraction") +
                      ": needs guidance.predictor_drop \"split\" (it scales the predictors' "
                      "drops)");

  auto w = c.section("world_model");
  auto& m = o.world_model;
  m.deter = w.integer("deter", m.deter, 1, 8192);
  m.hidden = w.integer("hidden", m.hidden, 1, 8192);
  m.groups = w.integer("groups", m.groups, 1, 256);
  m.classes = w.integer("classes", m.classes, 2, 256);
  m.gaussian = w.choice("latent", m.gaussian ? "gaussian" : "categorical",
                        {"categorical", "gaussian"}) == "gaussian";
  m.gaussian_dim = w.integer("gaussian_dim", m.gaussian_dim, 1, 4096);
  m.embed = w.integer("embed", m.embed, 1, 8192);
  m.unimix = w.real("unimix", m.unimix, 0.0, 1.0);
  m.kl_dynamics = w.real("kl_dynamics", m.kl_dynamics, 0.0);
  m.kl_representation = w.real("kl_representation", m.kl_representation, 0.0);
  m.free_bits = w.real("free_bits", m.free_bits, 0.0);
  m.reward_head = w.enum_choice("reward_head", m.reward_head,
                                {{"two_hot", RewardHead::two_hot}, {"mse", RewardHead::mse}});
  m.lr = w.real("lr", m.lr, 1e-8, 1.0);
  m.grad_clip = w.real("grad_clip", m.grad_clip, 0.0);
  m.batch_size = w.integer("batch_size", m.batch_size, 1, 4096);
  m.sequence_length = w.integer("sequence_length", m.sequence_length, 0, 100000);
  m.eval_error_ema = w.real("eval_error_ema", m.eval_error_ema, 0.0, 1.0);

  auto h = c.section("horizon");
  o.horizon.mode = h.enum_choice(
      "mode", o.horizon.mode, {{"dynamic", HorizonMode::dynamic}, {"fixed", HorizonMode::fixed}});
  o.horizon.min = h.integer("min", o.horizon.min, 1, 10000);
  o.horizon.max = h.integer("max", o.horizon.max, o.horizon.min, 10000);
  o.horizon.fixed = h.integer("fixed", o.horizon.fixed, 1, 10000);
  o.horizon.error_scale = h.real("error_scale", o.horizon.error_scale, 1e-9);

  auto b = c.section("behaviour");
  auto& p = o.behaviour;
  p.algo = b.enum_choice(
      "algo", p.algo, {{"ppo", BehaviourAlgo::ppo}, {"actor_critic", BehaviourAlgo::actor_critic}});
  p.starts = b.integer("starts", p.starts, 1, 1 << 20);
  p.ppo = parse_ppo_options(b, p.ppo);
  p.lr = b.real("lr", p.lr, 1e-8, 1.0);
  p.critic_lr = b.real("critic_lr", p.critic_lr, 1e-8, 1.0);
  p.hidden = b.integer("hidden", p.hidden, 1, 4096);
  p.avail_threshold = b.real("avail_threshold", p.avail_threshold, 0.0, 1.0);
  p.advantage_scale = b.enum_choice(
      "advantage_scale", p.advantage_scale,
      {{"batch_std", AdvantageScale::batch_std}, {"return_range", AdvantageScale::return_range}});
  p.advantage_min_std = b.real("advantage_min_std", p.advantage_min_std, 0.0, 1e6);
  if (p.advantage_min_std > 0 && p.advantage_scale != AdvantageScale::batch_std)
    throw ConfigError(b.key_path("advantage_min_std") +
                      ": a floor on the batch's standard deviation, so it needs "
                      "advantage_scale \"batch_std\"");
  p.actor_input =
      b.enum_choice("actor_input", p.actor_input,
                    {{"purified", ActorInput::purified}, {"decoded", ActorInput::decoded}});
  const std::vector<std::pair<std::string, PurifyNoise>> noises = {
      {"sampled", PurifyNoise::sampled}, {"none", PurifyNoise::none}};
  p.actor_last_action = b.flag("actor_last_action", p.actor_last_action);
  p.greedy_noise = b.enum_choice("greedy_noise", p.greedy_noise, noises);
  p.explore_noise = b.enum_choice("explore_noise", p.explore_noise, noises);
  p.real_episodes = b.integer("real_episodes", p.real_episodes, 0, 1 << 20);
  p.real_epochs = b.integer("real_epochs", p.real_epochs, 1, 10000);
  p.real_mini_batch = b.integer("real_mini_batch", p.real_mini_batch, 1, 1 << 20);
  p.real_ratio = b.enum_choice("real_ratio", p.real_ratio,
                               {{"acting", RealRatio::acting}, {"proximal", RealRatio::proximal}});
  p.real_target_kl = b.real("real_target_kl", p.real_target_kl, 0.0);
  p.greedy_episodes_every = b.integer("greedy_episodes_every", p.greedy_episodes_every, 0, 1 << 20);
  p.greedy_weights = b.enum_choice("greedy_weights", p.greedy_weights,
                                   {{"current", GreedyWeights::current},
                                    {"average", GreedyWeights::average},
                                    {"actor_average", GreedyWeights::actor_average}});
  p.greedy_average_half_life = b.real("greedy_average_half_life", p.greedy_average_half_life, 1e-6);

  auto f = c.section("fine_tune");
  auto& t = o.fine_tune;
  t.lr_scale = f.real("lr_scale", 1.0, 0.0, 1e3);
  t.real_epochs = f.integer("real_epochs", p.real_epochs, 1, 10000);
  t.real_target_kl = f.real("real_target_kl", p.real_target_kl, 0.0);
  const bool tuned =
      t.lr_scale != 1.0 || t.real_epochs != p.real_epochs || t.real_target_kl != p.real_target_kl;
  if (tuned && (o.behaviour_updates_until == 0 || p.real_episodes == 0))
    throw ConfigError(c.key_path("fine_tune") +
                      ": sets the real update past behaviour_updates_until, so it needs "
                      "behaviour_updates_until > 0 and behaviour.real_episodes > 0 (got " +
                      std::to_string(o.behaviour_updates_until) + " and " +
                      std::to_string(p.real_episodes) + ")");
  return o;
}

}  // namespace utopia::algos
