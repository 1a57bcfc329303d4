// The registry of environments and wrappers, and the parsing of an `env` config section.
#pragma once

#include <string>
#include <vector>

#include "envs/env.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::envs {

struct CatalogEntry {
  std::string name;
  std::string description;
  std::vector<std::string> variants;  // maps or variants, for `utopia list`
};

const std::vector<CatalogEntry>& env_catalog();
const std::vector<CatalogEntry>& wrapper_catalog();

// Reads an `env` section: {"name": ..., <the env's own keys>, "wrappers": [{"name": ...}, ...]}
// and returns a maker of fresh copies. Throws ConfigError for a bad section.
EnvMaker parse_env_config(ConfigReader& env_config);

}  // namespace utopia::envs
