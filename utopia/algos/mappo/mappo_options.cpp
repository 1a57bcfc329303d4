#include "utopia/algos/mappo/mappo_options.h"

#include "utopia/core/config.h"
#include "utopia/core/errors.h"

namespace utopia::algos {

MappoOptions parse_mappo_options(ConfigReader& c, const std::string& name) {
  MappoOptions o;
  if (name == "ippo") {
    o.critic_input = CriticInput::observation;
  } else if (c.choice("critic_input", "state", {"state", "agent_specific"}) == "agent_specific") {
    o.critic_input = CriticInput::agent_specific;
  }
  o.recurrent = c.flag("recurrent", o.recurrent);
  o.hidden = c.integer("hidden", o.hidden, 1, 4096);
  o.layer_norm_input = c.flag("layer_norm_input", o.layer_norm_input);
  o.agent_id = c.flag("agent_id", o.agent_id);
  o.lr = c.real("lr", o.lr, 1e-8, 1.0);
  o.critic_lr = c.real("critic_lr", o.critic_lr, 1e-8, 1.0);
  o.optim_eps = c.real("optim_eps", o.optim_eps, 0.0, 1.0);
  o.ppo = parse_ppo_options(c, o.ppo);
  o.data_chunk_length = c.integer("data_chunk_length", o.data_chunk_length, 0, 100000);
  o.value_norm = c.flag("value_norm", o.value_norm);
  o.popart = c.flag("popart", o.popart);
  if (o.popart && !o.value_norm)
    throw ConfigError(c.key_path("popart") +
                      ": PopArt rescales the critic by the value statistics, so it needs "
                      "value_norm: true");
  return o;
}

}  // namespace utopia::algos
