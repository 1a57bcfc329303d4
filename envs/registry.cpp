#include "envs/registry.h"

#include <functional>
#include <stdexcept>

#include "envs/external/external_env.h"
#include "envs/mmdp/mmdp.h"
#include "envs/smacsim/smacsim.h"
#include "envs/tiger_trap/tiger_trap.h"
#include "envs/wrappers/wrapper.h"
#include "utopia/core/config.h"
#include "utopia/core/rng.h"

namespace utopia::envs {

namespace {

using EnvParser = std::function<EnvMaker(ConfigReader&)>;
using Wrap = std::function<std::unique_ptr<Env>(std::unique_ptr<Env>, uint64_t salt)>;
using WrapperParser = std::function<Wrap(ConfigReader&)>;

struct EnvRegistration {
  CatalogEntry entry;
  EnvParser parse;
};

struct WrapperRegistration {
  CatalogEntry entry;
  WrapperParser parse;
};

const std::vector<EnvRegistration>& env_registry() {
  static const std::vector<EnvRegistration> registry = {
      {{"mmdp",
        "the paper's two-agent rebound toy (Fig. 3a); metric: end step (optimum 5)",
        {"goal_reward=1", "goal_reward=20"}},
       [](ConfigReader& c) -> EnvMaker {
         MmdpOptions o = parse_mmdp_options(c);
         return [o] { return std::make_unique<Mmdp>(o); };
       }},
      {{"tiger_trap", "two tigers, a trap and the meat (Fig. 1); team optimum 9, alone 0", {}},
       [](ConfigReader& c) -> EnvMaker {
         TigerTrapOptions o = parse_tiger_trap_options(c);
         return [o] { return std::make_unique<TigerTrap>(o); };
       }},
      {{"smacsim", "SMAC-compatible combat simulator (maps by SMAC's names, key env.map)",
        smacsim::map_names()},
       [](ConfigReader& c) -> EnvMaker {
         smacsim::SmacsimOptions o = smacsim::parse_smacsim_options(c);
         return [o] { return std::make_unique<smacsim::Smacsim>(o); };
       }},
      {{"external",
        "an env in a child process over docs/external_protocol.md (key env.command; the "
        "Python servers in python/utopia_env: SMAC, SMAClite, PettingZoo, mmdp)",
        {}},
       [](ConfigReader& c) -> EnvMaker {
         ExternalEnvOptions o = parse_external_options(c);
         return [o] { return std::make_unique<ExternalEnv>(o); };
       }},
  };
  return registry;
}

const std::vector<WrapperRegistration>& wrapper_registry() {
  static const std::vector<WrapperRegistration> registry = {
      {{"distractors", "k AR(1) features per agent, untouched by actions (the paper's y)", {}},
       [](ConfigReader& c) -> Wrap {
         DistractorsOptions o;
         o.k = static_cast<int>(c.integer("k", o.k, 1, 4096));
         o.rho = c.real("rho", o.rho, 0.0, 0.9999);
         return [o](std::unique_ptr<Env> inner, uint64_t salt) {
           return std::make_unique<Distractors>(std::move(inner), o, salt);
         };
       }},
      {{"controlled_distractors",
        "k features per agent that its own action moves, reward-irrelevant (the paper's z)",
        {}},
       [](ConfigReader& c) -> Wrap {
         ControlledDistractorsOptions o;
         o.k = static_cast<int>(c.integer("k", o.k, 1, 4096));
         o.max_step = c.real("max_step", o.max_step, 0.0, 2.0);
         o.map_seed = static_cast<uint64_t>(c.integer("map_seed", 0, 0));
         return [o](std::unique_ptr<Env> inner, uint64_t salt) {
           return std::make_unique<ControlledDistractors>(std::move(inner), o, salt);
         };
       }},
      {{"obs_noise", "Gaussian noise of scale sigma on every observation feature", {}},
       [](ConfigReader& c) -> Wrap {
         ObsNoiseOptions o;
         o.sigma = c.real("sigma", o.sigma, 0.0, 100.0);
         return [o](std::unique_ptr<Env> inner, uint64_t salt) {
           return std::make_unique<ObsNoise>(std::move(inner), o, salt);
         };
       }},
  };
  return registry;
}

template <typename Registration>
std::vector<std::string> names_of(const std::vector<Registration>& registry) {
  std::vector<std::string> names;
  for (const auto& r : registry) names.push_back(r.entry.name);
  return names;
}

template <typename Registration>
const Registration& find_by_name(const std::vector<Registration>& registry,
                                 const std::string& name) {
  for (const auto& r : registry)
    if (r.entry.name == name) return r;
  throw std::logic_error("unregistered name " + name);  // choice() validated it
}

}  // namespace

const std::vector<CatalogEntry>& env_catalog() {
  static const std::vector<CatalogEntry> catalog = [] {
    std::vector<CatalogEntry> out;
    for (const auto& r : env_registry()) out.push_back(r.entry);
    return out;
  }();
  return catalog;
}

const std::vector<CatalogEntry>& wrapper_catalog() {
  static const std::vector<CatalogEntry> catalog = [] {
    std::vector<CatalogEntry> out;
    for (const auto& r : wrapper_registry()) out.push_back(r.entry);
    return out;
  }();
  return catalog;
}

EnvMaker parse_env_config(ConfigReader& env_config) {
  std::string name = env_config.required_choice("name", names_of(env_registry()));
  EnvMaker base = find_by_name(env_registry(), name).parse(env_config);
  std::vector<std::pair<Wrap, uint64_t>> wraps;
  auto wrapper_configs = env_config.section_list("wrappers");
  for (size_t i = 0; i < wrapper_configs.size(); ++i) {
    ConfigReader& w = wrapper_configs[i];
    std::string wrapper_name = w.required_choice("name", names_of(wrapper_registry()));
    Wrap wrap = find_by_name(wrapper_registry(), wrapper_name).parse(w);
    wraps.emplace_back(std::move(wrap), derive_seed(stream_id(wrapper_name), i));
  }
  return [base, wraps] {
    std::unique_ptr<Env> env = base();
    for (const auto& [wrap, salt] : wraps) env = wrap(std::move(env), salt);
    return env;
  };
}

}  // namespace utopia::envs
