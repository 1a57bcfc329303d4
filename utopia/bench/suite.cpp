#include "utopia/bench/suite.h"

#include <algorithm>
#include <filesystem>
#include <map>

#include <fmt/format.h>

#include "utopia/core/config.h"
#include "utopia/core/errors.h"
#include "utopia/core/experiment_file.h"
#include "utopia/runner/experiment.h"

namespace utopia::bench {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

struct Entry {
  std::string label, experiment;
  std::vector<std::string> overrides;
};

// One axis of the grid: each value has a label (the tables' column) and the overrides it
// applies: `key` with `values` (and optional `labels`), or `variants` of named sets.
struct Axis {
  std::string name;
  std::vector<std::pair<std::string, std::vector<std::string>>> values;
};

struct Preset {
  std::vector<int64_t> seeds;
  std::vector<std::string> overrides;
  std::map<std::string, std::vector<std::string>> overrides_for;  // by entry label
  std::vector<int64_t> budgets;
};

// {"algo.lr": 3e-4, ...} as PATH=VALUE overrides.
std::vector<std::string> overrides_of(ConfigReader& reader, const std::string& key) {
  json set = reader.value(key, json::object());
  if (!set.is_object())
    throw ConfigError(
        fmt::format("config key \"{}\" has the wrong type: expected an object of PATH: VALUE.",
                    reader.key_path(key)));
  std::vector<std::string> out;
  for (auto it = set.begin(); it != set.end(); ++it) out.push_back(it.key() + "=" + it->dump());
  return out;
}

std::string text_of(const json& value) {
  return value.is_string() ? value.get<std::string>() : value.dump();
}

Preset read_preset(const json& presets, const std::string& name,
                   const std::vector<std::string>& labels) {
  if (!presets.is_object() || presets.empty())
    throw ConfigError(
        "config key \"presets\" is missing: a suite names its budgets per preset, "
        "e.g. {\"quick\": {...}, \"full\": {...}}.");
  auto it = presets.find(name);
  if (it == presets.end()) {
    std::string known;
    for (auto p = presets.begin(); p != presets.end(); ++p)
      known += (known.empty() ? "\"" : ", \"") + p.key() + "\"";
    throw ConfigError(
        fmt::format("the suite has no preset \"{}\": its presets are {}.", name, known));
  }
  json resolved = json::object();
  ConfigReader reader(*it, resolved, "presets." + name);
  Preset p;
  p.seeds = reader.integer_list("seeds", {}, 0);
  p.overrides = overrides_of(reader, "set");
  // {"UTOPIA": {"algo.prefill_steps": 1000}}: keys only some entries' algorithms have.
  const json per_entry = reader.value("set_for", json::object());
  if (!per_entry.is_object())
    throw ConfigError(fmt::format("config key \"{}\" must be an object of entry labels.",
                                  reader.key_path("set_for")));
  for (auto e = per_entry.begin(); e != per_entry.end(); ++e) {
    if (std::find(labels.begin(), labels.end(), e.key()) == labels.end())
      throw ConfigError(fmt::format("config key \"{}.{}\" names no entry of the suite.",
                                    reader.key_path("set_for"), e.key()));
    json entry_resolved = json::object();
    ConfigReader entry(per_entry, entry_resolved, reader.key_path("set_for"));
    p.overrides_for[e.key()] = overrides_of(entry, e.key());
  }
  p.budgets = reader.integer_list("budgets", {}, 1);
  check_unknown_keys(*it, resolved, "presets." + name);
  return p;
}

}  // namespace

std::string Cell::group() const {
  if (axes.empty()) return "-";
  std::string out;
  for (const auto& [name, value] : axes) out += (out.empty() ? "" : " ") + name + "=" + value;
  return out;
}

std::string slug(const std::string& text) {
  std::string out;
  for (char c : text) {
    bool plain = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                 c == '-' || c == '_' || c == '.' || c == '=';
    out += plain ? c : '_';
  }
  if (out.empty() || out == "." || out == "..") out = "_" + out;
  return out;
}

Suite load_suite(const std::string& path, const std::vector<std::string>& sets,
                 const std::string& preset_name) {
  Suite suite;
  suite.path = path;
  suite.preset = preset_name;
  try {
    json input = load_experiment_file(path, "suite file");
    for (const auto& s : sets) apply_override(input, s);
    json resolved = json::object();
    ConfigReader root(input, resolved, "");
    suite.description = root.text("description", "");
    const fs::path base = fs::absolute(path).parent_path();

    std::vector<Entry> entries;
    for (ConfigReader& e : root.section_list("entries")) {
      Entry entry;
      entry.label = e.text("label", "");
      entry.experiment = e.text("experiment", "");
      if (entry.label.empty() || entry.experiment.empty())
        throw ConfigError(fmt::format(
            "config key \"{}\" is missing: every entry needs a \"label\" and an \"experiment\".",
            e.key_path(entry.label.empty() ? "label" : "experiment")));
      fs::path file = entry.experiment;
      entry.experiment = (file.is_absolute() ? file : base / file).lexically_normal().string();
      entry.overrides = overrides_of(e, "set");
      for (const Entry& other : entries)
        if (other.label == entry.label)
          throw ConfigError(
              fmt::format("config key \"{}\": the label \"{}\" is used twice; labels name the "
                          "tables' rows and must differ.",
                          e.key_path("label"), entry.label));
      entries.push_back(std::move(entry));
    }
    std::vector<int64_t> seeds = root.integer_list("seeds", {1}, 0);

    std::vector<Axis> axes;
    for (ConfigReader& a : root.section_list("axes")) {
      Axis axis;
      const std::string key = a.text("key", "");
      axis.name = a.text("name", key);
      std::vector<ConfigReader> variants = a.section_list("variants");
      if (key.empty() == variants.empty())
        throw ConfigError(fmt::format(
            "config key \"{}\": an axis has either a \"key\" with its \"values\" (e.g. "
            "\"env.map\", [\"3m\", \"8m\"]) or \"variants\", each a \"label\" and a \"set\".",
            a.key_path(key.empty() ? "key" : "variants")));
      if (axis.name.empty())
        throw ConfigError(
            fmt::format("config key \"{}\" is missing: an axis of variants "
                        "needs a name.",
                        a.key_path("name")));
      for (ConfigReader& v : variants) {
        std::string label = v.text("label", "");
        if (label.empty())
          throw ConfigError(
              fmt::format("config key \"{}\" is missing: every variant needs a "
                          "label.",
                          v.key_path("label")));
        axis.values.emplace_back(label, overrides_of(v, "set"));
      }
      if (!key.empty()) {
        json values = a.value("values", json::array());
        if (!values.is_array() || values.empty())
          throw ConfigError(fmt::format(
              "config key \"{}\" must be a non-empty array of the values the axis takes.",
              a.key_path("values")));
        std::vector<std::string> labels = a.text_list("labels", {});
        if (!labels.empty() && labels.size() != values.size())
          throw ConfigError(fmt::format("config key \"{}\" must name each of the {} values.",
                                        a.key_path("labels"), values.size()));
        for (size_t i = 0; i < values.size(); ++i)
          axis.values.emplace_back(labels.empty() ? text_of(values[i]) : labels[i],
                                   std::vector<std::string>{key + "=" + values[i].dump()});
      }
      axes.push_back(std::move(axis));
    }

    const json presets = root.value("presets", json::object());

    ConfigReader report = root.section("report");
    ReportOptions& r = suite.report;
    r.metric = report.text("metric", r.metric);
    r.higher_is_better = report.flag("higher_is_better", r.higher_is_better);
    if (report.has("threshold")) r.threshold = report.real("threshold", 0.0);
    r.threshold_metric = report.text("threshold_metric", "");
    r.bootstrap_resamples =
        static_cast<int>(report.integer("bootstrap_resamples", r.bootstrap_resamples, 10, 1000000));
    check_unknown_keys(input, resolved);  // before the checks below: a typo explains them
    if (entries.empty())
      throw ConfigError("config key \"entries\" is missing or empty: the grid has no cells.");
    std::vector<std::string> labels;
    for (const Entry& e : entries) labels.push_back(e.label);
    Preset preset = read_preset(presets, preset_name, labels);
    if (!preset.seeds.empty()) seeds = preset.seeds;
    if (seeds.empty()) throw ConfigError("config key \"seeds\" is empty: the grid has no cells.");
    r.budgets = preset.budgets;

    // entries x axis values (the first axis varies slowest) x seeds
    std::vector<std::vector<size_t>> combos = {{}};
    for (const Axis& axis : axes) {
      std::vector<std::vector<size_t>> next;
      for (const auto& combo : combos)
        for (size_t v = 0; v < axis.values.size(); ++v) {
          next.push_back(combo);
          next.back().push_back(v);
        }
      combos = std::move(next);
    }
    for (const Entry& entry : entries)
      for (const auto& combo : combos)
        for (int64_t seed : seeds) {
          Cell cell;
          cell.label = entry.label;
          cell.seed = static_cast<uint64_t>(seed);
          cell.experiment = entry.experiment;
          cell.overrides = entry.overrides;
          cell.dir = "runs/" + slug(entry.label);
          for (size_t a = 0; a < axes.size(); ++a) {
            const auto& [value_label, value_overrides] = axes[a].values[combo[a]];
            cell.axes.emplace_back(axes[a].name, value_label);
            for (const auto& o : value_overrides) cell.overrides.push_back(o);
            cell.dir += "/" + slug(axes[a].name + "=" + value_label);
          }
          for (const auto& o : preset.overrides) cell.overrides.push_back(o);
          if (auto f = preset.overrides_for.find(entry.label); f != preset.overrides_for.end())
            for (const auto& o : f->second) cell.overrides.push_back(o);
          cell.overrides.push_back("train.threads=1");  // cells run side by side
          cell.dir += fmt::format("/seed{}", seed);
          cell.id = cell.label;
          for (const auto& [name, value] : cell.axes) cell.id += "/" + name + "=" + value;
          cell.id += fmt::format("/seed{}", seed);
          try {
            runner::Experiment x =
                runner::load_experiment(cell.experiment, cell.overrides, cell.seed);
            cell.config = x.config;
            cell.env_steps = x.train.env_steps;
            cell.episodes = x.train.episodes;
          } catch (const ConfigError& error) {
            throw ConfigError(fmt::format("cell {}: {}", cell.id, error.what()));
          }
          for (const Cell& other : suite.cells)
            if (other.id == cell.id)
              throw ConfigError(
                  fmt::format("cell {} appears twice (a seed or an axis value "
                              "is listed twice).",
                              cell.id));
          suite.cells.push_back(std::move(cell));
        }
  } catch (const ConfigError& error) {
    std::string what = error.what();
    if (what.find(path) != std::string::npos) throw;
    throw ConfigError(fmt::format("{} (suite file \"{}\")", what, path));
  }
  return suite;
}

}  // namespace utopia::bench
