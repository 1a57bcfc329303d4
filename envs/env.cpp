#include <string>
#include <vector>

#include <fmt/format.h>

#include "envs/env.h"
#include "utopia/core/errors.h"

namespace utopia::envs {

void check_actions(const Env& env, const int64_t* actions) {
  const EnvSpec& spec = env.spec();
  std::vector<uint8_t> avail(static_cast<size_t>(spec.n_agents * spec.n_actions));
  env.write_avail_actions(avail.data());
  check_actions(env, actions, avail.data());
}

void check_actions(const Env& env, const int64_t* actions, const uint8_t* avail) {
  const EnvSpec& spec = env.spec();
  for (int i = 0; i < spec.n_agents; ++i) {
    int64_t a = actions[i];
    const uint8_t* row = avail + i * spec.n_actions;
    if (a >= 0 && a < spec.n_actions && row[a]) continue;
    std::string legal;
    for (int j = 0; j < spec.n_actions; ++j)
      if (row[j]) legal += (legal.empty() ? "" : ", ") + std::to_string(j);
    throw InvalidActionError(fmt::format(
        "agent {} of {} cannot take action {} at step {}: its available actions are {{{}}}.", i,
        spec.name, a, env.episode_step(), legal));
  }
}

}  // namespace utopia::envs
