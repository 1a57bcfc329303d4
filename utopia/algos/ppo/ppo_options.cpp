#include "utopia/algos/ppo/ppo_options.h"

#include <algorithm>

#include "utopia/core/config.h"
#include "utopia/core/errors.h"

namespace utopia::algos {

PpoOptions parse_ppo_options(ConfigReader& c, const PpoOptions& defaults) {
  c.refuse_renamed("epochs", "ppo_epochs");
  c.refuse_renamed("minibatches", "num_mini_batch");
  PpoOptions o = defaults;
  o.ppo_epochs = c.integer("ppo_epochs", o.ppo_epochs, 1, 1000);
  o.num_mini_batch = c.integer("num_mini_batch", o.num_mini_batch, 1, 4096);
  o.clip = c.real("clip", o.clip, 0.0, 10.0);
  o.value_clip = c.real("value_clip", o.value_clip, 0.0, 1e6);
  o.huber_delta = c.real("huber_delta", o.huber_delta, 0.0, 1e6);
  o.entropy_coef = c.real("entropy_coef", o.entropy_coef, 0.0, 10.0);
  o.entropy_schedule =
      c.enum_choice("entropy_schedule", o.entropy_schedule,
                    {{"constant", EntropySchedule::constant}, {"linear", EntropySchedule::linear}});
  o.entropy_final = c.real("entropy_final", o.entropy_final, 0.0, 10.0);
  o.entropy_decay_env_steps = c.integer("entropy_decay_env_steps", o.entropy_decay_env_steps, 0);
  if (o.entropy_schedule == EntropySchedule::linear && o.entropy_decay_env_steps == 0)
    throw ConfigError(c.key_path("entropy_decay_env_steps") +
                      ": required with entropy_schedule \"linear\" (expected a positive env "
                      "step count)");
  o.lr_schedule =
      c.enum_choice("lr_schedule", o.lr_schedule,
                    {{"constant", LrSchedule::constant}, {"linear", LrSchedule::linear}});
  o.lr_decay_env_steps = c.integer("lr_decay_env_steps", o.lr_decay_env_steps, 0);
  if (o.lr_schedule == LrSchedule::linear && o.lr_decay_env_steps == 0)
    throw ConfigError(c.key_path("lr_decay_env_steps") +
                      ": required with lr_schedule \"linear\" (expected a positive env step "
                      "count at which the learning rates reach 0, usually train.env_steps)");
  o.value_coef = c.real("value_coef", o.value_coef, 0.0, 100.0);
  o.grad_clip = c.real("grad_clip", o.grad_clip, 0.0);
  o.gamma = c.real("gamma", o.gamma, 0.0, 1.0);
  o.gae_lambda = c.real("gae_lambda", o.gae_lambda, 0.0, 1.0);
  return o;
}

double linear_schedule(double start, double end, int64_t env_steps, int64_t end_env_steps) {
  const double done =
      std::min(1.0, static_cast<double>(env_steps) / static_cast<double>(end_env_steps));
  return start * (1.0 - done) + end * done;
}

double entropy_coef_at(const PpoOptions& o, int64_t env_steps) {
  if (o.entropy_schedule == EntropySchedule::constant) return o.entropy_coef;
  return linear_schedule(o.entropy_coef, o.entropy_final, env_steps, o.entropy_decay_env_steps);
}

double lr_factor_at(const PpoOptions& o, int64_t env_steps) {
  if (o.lr_schedule == LrSchedule::constant) return 1.0;
  return linear_schedule(1.0, 0.0, env_steps, o.lr_decay_env_steps);
}

}  // namespace utopia::algos
