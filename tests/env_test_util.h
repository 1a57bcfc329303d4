// Helpers shared by the env tests.
#pragma once

#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "envs/registry.h"
#include "utopia/core/config.h"

namespace utopia::test {

// Builds an env from an `env` config given as JSON text.
inline envs::EnvMaker env_maker(const std::string& json_text) {
  nlohmann::json input = nlohmann::json::parse(json_text);
  nlohmann::json resolved;
  ConfigReader reader(input, resolved, "env");
  envs::EnvMaker maker = envs::parse_env_config(reader);
  check_unknown_keys(input, resolved, "env");
  return maker;
}

inline std::unique_ptr<envs::Env> make(const std::string& json_text) {
  return env_maker(json_text)();
}

}  // namespace utopia::test
