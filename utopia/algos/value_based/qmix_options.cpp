#include "utopia/algos/value_based/qmix_options.h"

#include <algorithm>

#include "utopia/core/config.h"

namespace utopia::algos {

QmixOptions parse_qmix_options(ConfigReader& c, const std::string& name) {
  QmixOptions o;
  o.mixer = name == "qmix" ? "qmix" : name == "vdn" ? "vdn" : "none";
  o.rnn_hidden = c.integer("rnn_hidden", o.rnn_hidden, 1, 4096);
  o.obs_agent_id = c.flag("obs_agent_id", o.obs_agent_id);
  o.obs_last_action = c.flag("obs_last_action", o.obs_last_action);
  if (o.mixer == "qmix") {
    o.mixing_embed = c.integer("mixing_embed", o.mixing_embed, 1, 4096);
    o.hypernet_hidden = c.integer("hypernet_hidden", o.hypernet_hidden, 1, 4096);
  }
  o.optimizer = c.choice("optimizer", o.optimizer, {"rmsprop", "adam"});
  o.lr = c.real("lr", o.lr, 1e-8, 1.0);
  if (o.optimizer == "rmsprop") o.optim_alpha = c.real("optim_alpha", o.optim_alpha, 0.0, 1.0);
  o.optim_eps = c.real("optim_eps", o.optim_eps, 0.0, 1.0);
  o.grad_clip = c.real("grad_clip", o.grad_clip, 0.0);
  o.batch_size = c.integer("batch_size", o.batch_size, 1, 1 << 20);
  o.updates_per_batch = c.integer("updates_per_batch", o.updates_per_batch, 1, 1000);
  o.gamma = c.real("gamma", o.gamma, 0.0, 1.0);
  o.td_lambda = c.real("td_lambda", o.td_lambda, 0.0, 1.0);
  o.double_q = c.flag("double_q", o.double_q);
  o.target_update_interval = c.integer("target_update_interval", o.target_update_interval, 1);
  o.target_tau = c.real("target_tau", o.target_tau, 0.0, 1.0);
  o.buffer_size = c.integer("buffer_size", o.buffer_size, 1, 1 << 24);
  o.epsilon_start = c.real("epsilon_start", o.epsilon_start, 0.0, 1.0);
  o.epsilon_finish = c.real("epsilon_finish", o.epsilon_finish, 0.0, 1.0);
  o.epsilon_anneal_steps = c.integer("epsilon_anneal_steps", o.epsilon_anneal_steps, 0);
  return o;
}

double epsilon_at(const QmixOptions& o, int64_t env_steps) {
  if (o.epsilon_anneal_steps <= 0) return o.epsilon_finish;
  double frac =
      std::min(1.0, static_cast<double>(env_steps) / static_cast<double>(o.epsilon_anneal_steps));
  return o.epsilon_start + frac * (o.epsilon_finish - o.epsilon_start);
}

}  // namespace utopia::algos
