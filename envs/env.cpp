#include <algorithm>
#include <cctype>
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

namespace {
std::string group_of(const std::string& feature) {
  size_t end = feature.size();
  while (end > 0 && std::isdigit(static_cast<unsigned char>(feature[end - 1]))) --end;
  return end == 0 ? feature : feature.substr(0, end);
}
}  // namespace

std::vector<ObsFeatureGroup> obs_feature_groups(const EnvSpec& spec) {
  std::vector<bool> is_noise(static_cast<size_t>(spec.obs_dim), false);
  for (int f : spec.noise_obs_features) is_noise[static_cast<size_t>(f)] = true;
  std::vector<ObsFeatureGroup> groups;
  for (int64_t f = 0; f < spec.obs_dim; ++f) {
    const auto i = static_cast<size_t>(f);
    const std::string feature =
        i < spec.obs_features.size() ? spec.obs_features[i] : "f" + std::to_string(f);
    const std::string name = is_noise[i] ? group_of(feature) : "task";
    auto it = std::find_if(groups.begin(), groups.end(),
                           [&](const ObsFeatureGroup& g) { return g.name == name; });
    if (it == groups.end()) it = groups.insert(groups.end(), ObsFeatureGroup{name, {}});
    it->features.push_back(f);
  }
  return groups;
}

std::vector<int64_t> obs_feature_entities(const EnvSpec& spec) {
  std::vector<bool> is_added(static_cast<size_t>(spec.obs_dim), false);
  for (int f : spec.noise_obs_features) is_added[static_cast<size_t>(f)] = true;
  std::vector<std::string> entities;
  std::vector<int64_t> out;
  for (int64_t f = 0; f < spec.obs_dim; ++f) {
    const auto i = static_cast<size_t>(f);
    // '#' starts no real feature's name: the singletons cannot meet an env's entity.
    const std::string entity = i < spec.obs_features.size() && !is_added[i]
                                   ? spec.obs_features[i].substr(0, spec.obs_features[i].find('_'))
                                   : "#" + std::to_string(f);
    auto it = std::find(entities.begin(), entities.end(), entity);
    if (it == entities.end()) it = entities.insert(entities.end(), entity);
    out.push_back(static_cast<int64_t>(it - entities.begin()));
  }
  return out;
}

}  // namespace utopia::envs
