#include "utopia/algos/registry.h"

#include "utopia/algos/mappo/mappo.h"
#include "utopia/algos/model_based/model_based.h"
#include "utopia/algos/scripted/scripted.h"
#include "utopia/algos/value_based/qmix.h"
#include "utopia/core/config.h"

namespace utopia::algos {

const std::vector<envs::CatalogEntry>& algorithm_catalog() {
  static const std::vector<envs::CatalogEntry> catalog = {
      {"qmix", "QMIX: recurrent agents, monotonic hypernetwork mixer on the state", {}},
      {"vdn", "VDN: recurrent agents, team value = sum of agent values", {}},
      {"iql", "IQL: independent recurrent Q-learners on the team reward", {}},
      {"mappo", "MAPPO: shared recurrent actor, centralised critic on the state, PPO", {}},
      {"ippo", "IPPO: as MAPPO, each agent's critic on its own observation", {}},
      {"utopia",
       "UTOPIA: guided-diffusion purified observations, RSSM world model, PPO in imagination",
       {}},
      {"dreamer_ma",
       "Dreamer-MA: shared observation encoder, concatenated latents, RSSM, PPO in imagination",
       {}},
      {"heuristic",
       "scripted: keep attacking the nearest visible enemy (walking into range), medivacs heal",
       {}},
      {"random", "scripted: uniform over the available actions", {}},
  };
  return catalog;
}

AlgorithmMaker parse_algo_config(ConfigReader& algo_config) {
  std::vector<std::string> names;
  for (const auto& entry : algorithm_catalog()) names.push_back(entry.name);
  std::string name = algo_config.required_choice("name", names);
  if (name == "mappo" || name == "ippo") {
    MappoOptions options = parse_mappo_options(algo_config, name);
    return [options](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
      return std::make_unique<Mappo>(spec, options, seed);
    };
  }
  if (name == "utopia" || name == "dreamer_ma") {
    ModelBasedOptions options = parse_model_based_options(algo_config, name);
    return [options](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
      return std::make_unique<ModelBased>(spec, options, seed);
    };
  }
  if (name == "random")
    return [](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
      return std::make_unique<RandomPolicy>(spec, seed);
    };
  if (name == "heuristic") {
    HeuristicOptions options = parse_heuristic_options(algo_config);
    return [options](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
      return std::make_unique<HeuristicPolicy>(spec, seed, options);
    };
  }
  QmixOptions options = parse_qmix_options(algo_config, name);
  return [options](const envs::EnvSpec& spec, uint64_t seed) -> std::unique_ptr<Algorithm> {
    return std::make_unique<Qmix>(spec, options, seed);
  };
}

}  // namespace utopia::algos
