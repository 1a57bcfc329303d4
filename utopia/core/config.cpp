#include "utopia/core/config.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "utopia/core/errors.h"

namespace utopia {

using nlohmann::json;

namespace {

std::string type_name(const json& v) {
  if (v.is_boolean()) return "a boolean";
  if (v.is_number_integer() || v.is_number_unsigned()) return "an integer";
  if (v.is_number()) return "a number";
  if (v.is_string()) return "a string";
  if (v.is_array()) return "an array";
  if (v.is_object()) return "an object";
  return "null";
}

std::string join_quoted(const std::vector<std::string>& items) {
  std::string out;
  for (size_t i = 0; i < items.size(); ++i) out += (i ? ", \"" : "\"") + items[i] + "\"";
  return out;
}

// A value as messages show it: at most ~200 characters (a deeply nested value is cut, not
// dumped whole).
std::string shown(const json& value) {
  constexpr size_t kMax = 200;
  if (value.is_structured()) {
    // Dump only when small enough to be worth it: the size first, without recursion.
    if (value.size() > 20)
      return value.is_array() ? "[... " + std::to_string(value.size()) + " elements]" : "{...}";
  }
  std::string text;
  try {
    text = value.dump();
  } catch (const std::exception&) {
    return "(unprintable)";
  }
  return text.size() <= kMax ? text : text.substr(0, kMax) + "...";
}

[[noreturn]] void wrong_type(const std::string& path, const json& value, const std::string& want) {
  throw ConfigError(fmt::format("config key \"{}\" has the wrong type: expected {}, got {} ({}).",
                                path, want, type_name(value), shown(value)));
}

}  // namespace

ConfigReader::ConfigReader(const json& node, json& resolved, std::string path)
    : node_(&node), resolved_(&resolved), path_(std::move(path)) {
  if (!node.is_object() && !node.is_null())
    wrong_type(path_.empty() ? "(root)" : path_, node, "an object");
  if (!resolved_->is_object()) *resolved_ = json::object();
}

std::string ConfigReader::key_path(const std::string& key) const {
  return path_.empty() ? key : path_ + "." + key;
}

bool ConfigReader::has(const std::string& key) const { return find(key) != nullptr; }

const json* ConfigReader::find(const std::string& key) const {
  if (!node_->is_object()) return nullptr;
  auto it = node_->find(key);
  if (it == node_->end() || it->is_null()) return nullptr;
  return &*it;
}

double ConfigReader::real(const std::string& key, double default_value, double min, double max) {
  double value = default_value;
  if (const json* v = find(key)) {
    if (!v->is_number()) wrong_type(key_path(key), *v, "a number");
    value = v->get<double>();
  }
  if (!(value >= min && value <= max) || std::isnan(value)) {
    std::string range = max == std::numeric_limits<double>::max()
                            ? fmt::format(">= {}", min)
                            : fmt::format("in [{}, {}]", min, max);
    throw ConfigError(fmt::format("config key \"{}\" is out of range: {} is not {}.", key_path(key),
                                  value, range));
  }
  (*resolved_)[key] = value;
  return value;
}

int64_t ConfigReader::integer(const std::string& key, int64_t default_value, int64_t min,
                              int64_t max) {
  int64_t value = default_value;
  if (const json* v = find(key)) {
    bool integral_float = v->is_number_float() &&
                          std::floor(v->get<double>()) == v->get<double>() &&
                          std::abs(v->get<double>()) < 9e15;
    if (!v->is_number_integer() && !v->is_number_unsigned() && !integral_float)
      wrong_type(key_path(key), *v, "an integer");
    if (v->is_number_unsigned() && v->get<uint64_t>() > static_cast<uint64_t>(max))
      throw ConfigError(fmt::format("config key \"{}\" is out of range: {} is not <= {}.",
                                    key_path(key), v->get<uint64_t>(), max));
    value = integral_float ? static_cast<int64_t>(v->get<double>()) : v->get<int64_t>();
  }
  if (value < min || value > max) {
    std::string range = max == std::numeric_limits<int64_t>::max()
                            ? fmt::format(">= {}", min)
                            : fmt::format("in [{}, {}]", min, max);
    throw ConfigError(fmt::format("config key \"{}\" is out of range: {} is not {}.", key_path(key),
                                  value, range));
  }
  (*resolved_)[key] = value;
  return value;
}

bool ConfigReader::flag(const std::string& key, bool default_value) {
  bool value = default_value;
  if (const json* v = find(key)) {
    if (!v->is_boolean()) wrong_type(key_path(key), *v, "true or false");
    value = v->get<bool>();
  }
  (*resolved_)[key] = value;
  return value;
}

std::string ConfigReader::text(const std::string& key, const std::string& default_value) {
  std::string value = default_value;
  if (const json* v = find(key)) {
    if (!v->is_string()) wrong_type(key_path(key), *v, "a string");
    value = v->get<std::string>();
  }
  (*resolved_)[key] = value;
  return value;
}

std::vector<std::string> ConfigReader::text_list(const std::string& key,
                                                 const std::vector<std::string>& default_value) {
  std::vector<std::string> value = default_value;
  if (const json* v = find(key)) {
    bool all_strings = v->is_array();
    if (all_strings)
      for (const json& e : *v) all_strings = all_strings && e.is_string();
    if (!all_strings) wrong_type(key_path(key), *v, "an array of strings");
    value = v->get<std::vector<std::string>>();
  }
  (*resolved_)[key] = value;
  return value;
}

std::vector<int64_t> ConfigReader::integer_list(const std::string& key,
                                                const std::vector<int64_t>& default_value,
                                                int64_t min, int64_t max) {
  std::vector<int64_t> value = default_value;
  if (const json* v = find(key)) {
    bool all_integers = v->is_array();
    if (all_integers)
      for (const json& e : *v) all_integers = all_integers && e.is_number_integer();
    if (!all_integers) wrong_type(key_path(key), *v, "an array of integers");
    value.clear();
    for (const json& e : *v) {
      if (e.is_number_unsigned() && e.get<uint64_t>() > static_cast<uint64_t>(max))
        throw ConfigError(fmt::format("config key \"{}\" is out of range: {} is not <= {}.",
                                      key_path(key), e.get<uint64_t>(), max));
      int64_t x = e.get<int64_t>();
      if (x < min || x > max)
        throw ConfigError(fmt::format("config key \"{}\" is out of range: {} is not in [{}, {}].",
                                      key_path(key), x, min, max));
      value.push_back(x);
    }
  }
  (*resolved_)[key] = value;
  return value;
}

json ConfigReader::value(const std::string& key, const json& default_value) {
  const json* v = find(key);
  json out = v != nullptr ? *v : default_value;
  (*resolved_)[key] = out;
  return out;
}

void ConfigReader::refuse_renamed(const std::string& old_key, const std::string& new_key) const {
  if (find(old_key))
    throw ConfigError(
        fmt::format("unknown config key \"{}\" (did you mean \"{}\"?): it was renamed.",
                    key_path(old_key), key_path(new_key)));
}

std::string ConfigReader::choice(const std::string& key, const std::string& default_value,
                                 const std::vector<std::string>& allowed) {
  std::string value = text(key, default_value);
  if (std::find(allowed.begin(), allowed.end(), value) == allowed.end()) {
    std::string hint = closest_match(value, allowed);
    throw ConfigError(fmt::format(
        "config key \"{}\" has an unknown value \"{}\"{}: allowed are {}.", key_path(key), value,
        hint.empty() ? "" : fmt::format(" (did you mean \"{}\"?)", hint), join_quoted(allowed)));
  }
  return value;
}

std::string ConfigReader::required_choice(const std::string& key,
                                          const std::vector<std::string>& allowed) {
  if (!find(key))
    throw ConfigError(fmt::format("config key \"{}\" is required but missing: set it to one of {}.",
                                  key_path(key), join_quoted(allowed)));
  return choice(key, "", allowed);
}

int64_t ConfigReader::integer_choice(const std::string& key, int64_t default_value,
                                     const std::vector<int64_t>& allowed) {
  int64_t value = integer(key, default_value);
  if (std::find(allowed.begin(), allowed.end(), value) == allowed.end()) {
    std::string list;
    for (size_t i = 0; i < allowed.size(); ++i)
      list += (i ? ", " : "") + std::to_string(allowed[i]);
    throw ConfigError(
        fmt::format("config key \"{}\" has a value {} that is not allowed: use one of {}.",
                    key_path(key), value, list));
  }
  return value;
}

ConfigReader ConfigReader::section(const std::string& key) {
  static const json kEmpty = json::object();
  const json* v = find(key);
  if (v && !v->is_object()) wrong_type(key_path(key), *v, "an object");
  json& child = (*resolved_)[key];
  if (!child.is_object()) child = json::object();
  return ConfigReader(v ? *v : kEmpty, child, key_path(key));
}

std::vector<ConfigReader> ConfigReader::section_list(const std::string& key) {
  std::vector<ConfigReader> out;
  const json* v = find(key);
  json& list = (*resolved_)[key];
  list = json::array();
  if (!v) return out;
  if (!v->is_array()) wrong_type(key_path(key), *v, "an array of objects");
  for (size_t i = 0; i < v->size(); ++i) list.push_back(json::object());
  for (size_t i = 0; i < v->size(); ++i) {
    const json& element = (*v)[i];
    std::string element_path = fmt::format("{}[{}]", key_path(key), i);
    if (!element.is_object()) wrong_type(element_path, element, "an object");
    out.emplace_back(element, list[i], element_path);
  }
  return out;
}

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1] ? 1u : 0u)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

std::string closest_match(const std::string& word, const std::vector<std::string>& candidates) {
  std::string best;
  size_t best_distance = std::numeric_limits<size_t>::max();
  for (const auto& c : candidates) {
    size_t d = edit_distance(word, c);
    if (d < best_distance) best_distance = d, best = c;
  }
  // A suggestion only when it is plausibly a typo: at most a third of the letters differ.
  if (best.empty() || best_distance > std::max<size_t>(2, word.size() / 3)) return "";
  return best;
}

void check_unknown_keys(const json& input, const json& resolved, const std::string& path) {
  if (input.is_object()) {
    if (!resolved.is_object()) return;  // read as a whole value by someone else
    std::vector<std::string> known;
    for (auto it = resolved.begin(); it != resolved.end(); ++it) known.push_back(it.key());
    for (auto it = input.begin(); it != input.end(); ++it) {
      std::string child_path = path.empty() ? it.key() : path + "." + it.key();
      auto match = resolved.find(it.key());
      if (match == resolved.end()) {
        std::string hint = closest_match(it.key(), known);
        std::string section = path.empty() ? "the top level" : "\"" + path + "\"";
        throw ConfigError(fmt::format(
            "unknown config key \"{}\"{}; valid keys in {} are {}.", child_path,
            hint.empty()
                ? ""
                : fmt::format(" (did you mean \"{}\"?)", path.empty() ? hint : path + "." + hint),
            section, join_quoted(known)));
      }
      check_unknown_keys(*it, *match, child_path);
    }
  } else if (input.is_array() && resolved.is_array() && resolved.size() == input.size()) {
    for (size_t i = 0; i < input.size(); ++i)
      check_unknown_keys(input[i], resolved[i], fmt::format("{}[{}]", path, i));
  }
}

}  // namespace utopia
