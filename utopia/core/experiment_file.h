// Loading experiment files: JSON, `extends` chains, and `--set PATH=VALUE` overrides.
#pragma once

#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace utopia {

// Reads `path` and, recursively, the files its `extends` key names (relative to the
// file that names them). Child values override parent values; objects merge key by
// key, anything else (arrays included) is replaced whole. The result has no `extends`.
// `kind` names the file in errors ("suite file" for a benchmark suite).
nlohmann::json load_experiment_file(const std::string& path,
                                    const std::string& kind = "experiment file");

// Applies "a.b.c=VALUE": VALUE is parsed as JSON, and taken as a plain string when it
// is not valid JSON (so --set env.name=mmdp works). Missing objects on the path are
// created; an index into an array is written as a number ("env.wrappers.0.k=3").
void apply_override(nlohmann::json& config, const std::string& assignment);

// Deep merge used by `extends`.
void merge_into(nlohmann::json& base, const nlohmann::json& overrides);

}  // namespace utopia
