// The registry of algorithms: one table of (name, description, parser). The parser reads
// the `algo` config section once (typed options, strict keys) and returns the maker that
// builds the algorithm for an env. docs/algorithm_interface.md says how to add one.
#pragma once

#include <string>
#include <vector>

#include "envs/registry.h"
#include "utopia/algos/algorithm.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

struct AlgorithmEntry {
  std::string name;
  std::string description;  // one line, shown by `utopia list`
  // Reads the section's options (`name` is the entry's name, for families that share a
  // parser) and returns the maker. Throws ConfigError.
  AlgorithmMaker (*parse)(ConfigReader& algo_config, const std::string& name);
};

const std::vector<AlgorithmEntry>& algorithm_registry();

// The registry as `utopia list` prints it.
std::vector<envs::CatalogEntry> algorithm_catalog();

// Reads an `algo` section ({"name": ..., <its options>}): an unknown name is a
// ConfigError listing the registered ones. Throws ConfigError.
AlgorithmMaker parse_algo_config(ConfigReader& algo_config);

}  // namespace utopia::algos
