// Run directories: where a run lives, and small JSON file helpers.
#pragma once

#include <optional>
#include <string>

#include <nlohmann/json.hpp>

namespace utopia::runner {

// `out` when given (it must not hold a run already), else runs/<name>/seed<seed>-<UTC time>.
std::string make_run_dir(const std::string& name, uint64_t seed,
                         const std::optional<std::string>& out);

// Writes pretty JSON through a temporary file and a rename.
void write_json_file(const std::string& path, const nlohmann::json& value);
nlohmann::json read_json_file(const std::string& path);

// The checkpoint a `--checkpoint latest|PATH` option names in a run directory.
std::string resolve_checkpoint(const std::string& run_dir, const std::string& which);

}  // namespace utopia::runner
