// The registry of algorithms and the parsing of an `algo` config section.
#pragma once

#include <vector>

#include "envs/registry.h"
#include "utopia/algos/algorithm.h"

namespace utopia {
class ConfigReader;
}

namespace utopia::algos {

const std::vector<envs::CatalogEntry>& algorithm_catalog();

// Reads an `algo` section ({"name": ..., <its options>}). Throws ConfigError.
AlgorithmMaker parse_algo_config(ConfigReader& algo_config);

}  // namespace utopia::algos
