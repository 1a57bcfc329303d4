#include "utopia/algos/registry.h"

#include "utopia/algos/mappo/mappo.h"
#include "utopia/algos/model_based/model_based.h"
#include "utopia/algos/scripted/scripted.h"
#include "utopia/algos/value_based/qmix.h"
#include "utopia/core/config.h"

namespace utopia::algos {

namespace {

// Reads an algorithm's options once and returns the maker that builds it with them.
template <typename Algo, typename Options>
AlgorithmMaker maker_with(Options options) {
  return [options](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
    return std::make_unique<Algo>(spec, options, seed);
  };
}

AlgorithmMaker make_qmix_family(ConfigReader& c, const std::string& name) {
  return maker_with<Qmix>(parse_qmix_options(c, name));
}
AlgorithmMaker make_mappo(ConfigReader& c, const std::string& name) {
  return maker_with<Mappo>(parse_mappo_options(c, name));
}
AlgorithmMaker make_model_based(ConfigReader& c, const std::string& name) {
  return maker_with<ModelBased>(parse_model_based_options(c, name));
}
AlgorithmMaker make_heuristic(ConfigReader& c, const std::string& /*name*/) {
  HeuristicOptions options = parse_heuristic_options(c);
  return [options](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
    return std::make_unique<HeuristicPolicy>(spec, seed, options);
  };
}
AlgorithmMaker make_random(ConfigReader& /*c*/, const std::string& /*name*/) {
  return [](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
    return std::make_unique<RandomPolicy>(spec, seed);
  };
}

}  // namespace

const std::vector<AlgorithmEntry>& algorithm_registry() {
  static const std::vector<AlgorithmEntry> registry = {
      {"qmix", "QMIX: recurrent agents, monotonic hypernetwork mixer on the state",
       make_qmix_family},
      {"vdn", "VDN: recurrent agents, team value = sum of agent values", make_qmix_family},
      {"iql", "IQL: independent recurrent Q-learners on the team reward", make_qmix_family},
      {"mappo", "MAPPO: shared recurrent actor, centralised critic on the state, PPO", make_mappo},
      {"ippo", "IPPO: as MAPPO, each agent's critic on its own observation", make_mappo},
      {"utopia",
       "UTOPIA: guided-diffusion purified observations, RSSM world model, PPO in imagination",
       make_model_based},
      {"dreamer_ma",
       "Dreamer-MA: shared observation encoder, concatenated latents, RSSM, PPO in imagination",
       make_model_based},
      {"heuristic",
       "scripted: keep attacking the nearest visible enemy (walking into range), medivacs heal",
       make_heuristic},
      {"random", "scripted: uniform over the available actions", make_random},
  };
  return registry;
}

std::vector<envs::CatalogEntry> algorithm_catalog() {
  std::vector<envs::CatalogEntry> catalog;
  for (const auto& entry : algorithm_registry())
    catalog.push_back({entry.name, entry.description, {}});
  return catalog;
}

AlgorithmMaker parse_algo_config(ConfigReader& algo_config) {
  std::vector<std::string> names;
  for (const auto& entry : algorithm_registry()) names.push_back(entry.name);
  const std::string name = algo_config.required_choice("name", names);
  for (const auto& entry : algorithm_registry())
    if (entry.name == name) return entry.parse(algo_config, name);
  throw std::logic_error("parse_algo_config: \"" + name +
                         "\" passed the check but is not registered");
}

}  // namespace utopia::algos
