#include "utopia/core/experiment_file.h"

#include <filesystem>
#include <fstream>

#include <fmt/format.h>

#include "utopia/core/errors.h"

namespace utopia {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

json read_json(const fs::path& path, const std::string& kind) {
  std::ifstream in(path);
  if (!in) throw ConfigError(fmt::format("cannot open {} \"{}\".", kind, path.string()));
  if (fs::is_directory(path))
    throw ConfigError(
        fmt::format("{} \"{}\" is a directory, not a JSON file.", kind, path.string()));
  // Nesting is capped: a value thousands of levels deep would overflow the stack of the
  // recursive code that reads, copies and prints JSON.
  constexpr int kMaxDepth = 64;
  auto depth_cap = [&](int depth, json::parse_event_t, json&) {
    if (depth > kMaxDepth)
      throw ConfigError(fmt::format("{} \"{}\" nests values more than {} levels deep.", kind,
                                    path.string(), kMaxDepth));
    return true;
  };
  try {
    return json::parse(in, depth_cap);
  } catch (const json::exception& e) {  // parse errors and out-of-range numbers (1e400)
    throw ConfigError(
        fmt::format("{} \"{}\" is not valid JSON: {}", kind, path.string(), e.what()));
  }
}

json load_recursive(const fs::path& path, const std::string& kind, std::vector<fs::path>& chain) {
  fs::path canonical = fs::weakly_canonical(path);
  for (const auto& p : chain)
    if (p == canonical)
      throw ConfigError(
          fmt::format("{} \"{}\" extends itself through a cycle.", kind, path.string()));
  chain.push_back(canonical);
  json config = read_json(path, kind);
  if (!config.is_object())
    throw ConfigError(
        fmt::format("{} \"{}\" must hold a JSON object at the top level.", kind, path.string()));
  if (auto it = config.find("extends"); it != config.end()) {
    if (!it->is_string())
      throw ConfigError(fmt::format("config key \"extends\" in \"{}\" must be a file path string.",
                                    path.string()));
    fs::path parent_path = path.parent_path() / it->get<std::string>();
    if (!fs::exists(parent_path))
      throw ConfigError(
          fmt::format("config key \"extends\" in \"{}\" names \"{}\", which does not exist.",
                      path.string(), parent_path.string()));
    config.erase(it);
    json parent = load_recursive(parent_path, kind, chain);
    merge_into(parent, config);
    config = std::move(parent);
  }
  chain.pop_back();
  return config;
}

}  // namespace

void merge_into(json& base, const json& overrides) {
  for (auto it = overrides.begin(); it != overrides.end(); ++it) {
    auto target = base.find(it.key());
    if (target != base.end() && target->is_object() && it->is_object())
      merge_into(*target, *it);
    else
      base[it.key()] = *it;
  }
}

json load_experiment_file(const std::string& path, const std::string& kind) {
  std::vector<fs::path> chain;
  return load_recursive(path, kind, chain);
}

void apply_override(json& config, const std::string& assignment) {
  auto eq = assignment.find('=');
  if (eq == std::string::npos || eq == 0)
    throw ConfigError(fmt::format(
        "override \"{}\" is not of the form PATH=VALUE (e.g. algo.lr=3e-4).", assignment));
  std::string path = assignment.substr(0, eq);
  std::string text = assignment.substr(eq + 1);
  json value = json::parse(text, nullptr, /*allow_exceptions=*/false);
  if (value.is_discarded()) value = text;

  json* node = &config;
  size_t start = 0;
  while (true) {
    size_t dot = path.find('.', start);
    std::string part =
        path.substr(start, dot == std::string::npos ? std::string::npos : dot - start);
    if (part.empty())
      throw ConfigError(fmt::format("override \"{}\" has an empty path component.", assignment));
    bool last = dot == std::string::npos;
    if (node->is_array()) {
      size_t index = 0;
      try {
        index = std::stoul(part);
      } catch (const std::exception&) {
        throw ConfigError(fmt::format(
            "override \"{}\": \"{}\" indexes an array and must be a number.", assignment, part));
      }
      if (index >= node->size())
        throw ConfigError(
            fmt::format("override \"{}\": index {} is past the end of an array of {}.", assignment,
                        index, node->size()));
      node = &(*node)[index];
    } else {
      if (!node->is_object()) *node = json::object();
      node = &(*node)[part];
    }
    if (last) break;
    start = dot + 1;
  }
  *node = value;
}

}  // namespace utopia
