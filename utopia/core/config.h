// Strict, self-documenting reading of JSON config sections.
//
// A ConfigReader reads the keys of one JSON object, each with its default and its
// allowed range, and writes every value it returns (default or given) into a
// "resolved" object. After a whole experiment has been read, check_unknown_keys()
// compares the input against the resolved tree: any input key that nothing read is
// unknown, and the error names its path and the closest key that exists.
#pragma once

#include <cstdint>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace utopia {

class ConfigReader {
 public:
  // `node` must outlive the reader; `resolved` receives the values read. `path` is the
  // dotted JSON path of `node` ("" for the root), used in error messages.
  ConfigReader(const nlohmann::json& node, nlohmann::json& resolved, std::string path);

  const std::string& path() const { return path_; }
  bool has(const std::string& key) const;

  double real(const std::string& key, double default_value,
              double min = -std::numeric_limits<double>::infinity(),
              double max = std::numeric_limits<double>::infinity());
  int64_t integer(const std::string& key, int64_t default_value,
                  int64_t min = std::numeric_limits<int64_t>::min(),
                  int64_t max = std::numeric_limits<int64_t>::max());
  bool flag(const std::string& key, bool default_value);
  std::string text(const std::string& key, const std::string& default_value);
  std::vector<std::string> text_list(const std::string& key,
                                     const std::vector<std::string>& default_value);
  std::vector<int64_t> integer_list(const std::string& key,
                                    const std::vector<int64_t>& default_value,
                                    int64_t min = std::numeric_limits<int64_t>::min(),
                                    int64_t max = std::numeric_limits<int64_t>::max());
  // Any JSON value, taken whole (its insides are not checked for unknown keys).
  nlohmann::json value(const std::string& key, const nlohmann::json& default_value);
  // A string that must be one of `allowed`.
  std::string choice(const std::string& key, const std::string& default_value,
                     const std::vector<std::string>& allowed);
  // Like choice(), but the key must be present.
  std::string required_choice(const std::string& key, const std::vector<std::string>& allowed);
  // An integer that must be one of `allowed`.
  int64_t integer_choice(const std::string& key, int64_t default_value,
                         const std::vector<int64_t>& allowed);

  // Throws ConfigError if the section holds `old_key`, a key renamed to `new_key`.
  void refuse_renamed(const std::string& old_key, const std::string& new_key) const;

  // A string that must be one of `names`, returned as its enum value.
  template <typename Enum>
  Enum enum_choice(const std::string& key, Enum default_value,
                   const std::vector<std::pair<std::string, Enum>>& names) {
    std::vector<std::string> allowed;
    std::string default_name;
    for (const auto& [name, value] : names) {
      allowed.push_back(name);
      if (value == default_value) default_name = name;
    }
    const std::string chosen = choice(key, default_name, allowed);
    for (const auto& [name, value] : names)
      if (name == chosen) return value;
    return default_value;
  }

  // A nested object (an empty one when absent).
  ConfigReader section(const std::string& key);
  // An array of objects (empty when absent), one reader per element.
  std::vector<ConfigReader> section_list(const std::string& key);

  // "env.lr" style path of a key of this section.
  std::string key_path(const std::string& key) const;

 private:
  const nlohmann::json* find(const std::string& key) const;

  const nlohmann::json* node_;
  nlohmann::json* resolved_;
  std::string path_;
};

// Throws ConfigError for the first key of `input` (recursively) absent from `resolved`,
// naming its path and the closest existing key.
void check_unknown_keys(const nlohmann::json& input, const nlohmann::json& resolved,
                        const std::string& path = "");

// Levenshtein distance, for "did you mean" suggestions.
size_t edit_distance(const std::string& a, const std::string& b);

// The candidate closest to `word`, or "" when none is plausibly a misspelling of it.
std::string closest_match(const std::string& word, const std::vector<std::string>& candidates);

}  // namespace utopia
