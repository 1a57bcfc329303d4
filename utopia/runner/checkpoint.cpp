#include "utopia/runner/checkpoint.h"

#include <algorithm>
#include <sstream>

#include <ATen/CPUGeneratorImpl.h>
#include <fmt/format.h>
#include <torch/torch.h>

#include "utopia/algos/serialize.h"
#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"

namespace utopia::runner {

using nlohmann::json;

namespace {

constexpr int kFormatVersion = 1;

torch::serialize::InputArchive open_archive(const std::string& path, json& meta) {
  std::string payload = read_checkpoint_file(path);
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(payload.data(), payload.size());
    meta = json::parse(algos::read_string(archive, "meta"));
  } catch (const std::exception& e) {
    throw CheckpointError(fmt::format("checkpoint \"{}\" cannot be read: {}", path, e.what()));
  }
  if (meta.value("format_version", 0) != kFormatVersion)
    throw CheckpointError(
        fmt::format("checkpoint \"{}\" has format version {}, this build reads {}.", path,
                    meta.value("format_version", 0), kFormatVersion));
  return archive;
}

void load_algorithm_from(torch::serialize::InputArchive& archive, const std::string& path,
                         algos::Algorithm& algorithm) {
  try {
    torch::serialize::InputArchive algo;
    archive.read("algorithm", algo);
    algorithm.load(algo);
  } catch (const CheckpointError&) {
    throw;
  } catch (const std::exception& e) {
    throw CheckpointError(fmt::format(
        "checkpoint \"{}\" does not fit this algorithm's networks or replay: {}", path, e.what()));
  }
}

// Resume and every reader of a saved policy (eval, digest, render, inspect-filter) load
// a checkpoint only into the experiment that wrote it; the message names the first key
// that differs.
void check_same_experiment(const std::string& path, const json& meta, const json& config) {
  const json theirs = experiment_identity(meta.at("config"));
  const json ours = without_keys_absent_from(experiment_identity(config), theirs);
  if (theirs == ours) return;
  const std::string pointer = json::diff(theirs, ours).at(0).at("path").get<std::string>();
  const std::string key = first_differing_key(theirs, ours);
  auto value_at = [&](const json& j) {
    const json::json_pointer at(pointer);
    if (!j.contains(at)) return std::string("absent");
    std::string text = j.at(at).dump();
    return text.size() > 80 ? text.substr(0, 80) + "..." : text;
  };
  throw CheckpointError(fmt::format(
      "checkpoint \"{}\" was written by a different experiment config ({}: {} there, {} here); "
      "refusing to load it.",
      path, key, value_at(theirs), value_at(ours)));
}

}  // namespace

json experiment_identity(json config) {
  config["train"].erase("env_steps");  // the budgets: `resume` may change them
  config["train"].erase("episodes");
  config.erase("name");
  config.erase("description");
  config.erase("log");
  config.erase("checkpoint");  // when the run saves itself changes none of its numbers
  return config;
}

json without_keys_absent_from(json ours, const json& older) {
  if (!ours.is_object() || !older.is_object()) return ours;
  for (auto it = ours.begin(); it != ours.end();) {
    auto there = older.find(it.key());
    if (there == older.end()) {
      it = ours.erase(it);
    } else {
      *it = without_keys_absent_from(*it, *there);
      ++it;
    }
  }
  return ours;
}

std::string first_differing_key(const json& a, const json& b) {
  std::string key = json::diff(a, b).at(0).at("path").get<std::string>().substr(1);
  std::replace(key.begin(), key.end(), '/', '.');
  return key;
}

void save_checkpoint(const std::string& path, const json& config, const TrainerState& state,
                     const algos::Algorithm& algorithm) {
  torch::serialize::OutputArchive archive;
  json meta = {{"format_version", kFormatVersion}, {"config", config}, {"state", state.to_json()}};
  algos::write_string(archive, "meta", meta.dump());
  torch::serialize::OutputArchive algo;
  algorithm.save(algo);
  archive.write("algorithm", algo);
  archive.write("torch_rng", at::detail::getDefaultCPUGenerator().get_state());
  write_checkpoint_file(path, [&](std::ostream& out) { archive.save_to(out); });
}

TrainerState load_checkpoint(const std::string& path, const json& config,
                             algos::Algorithm& algorithm) {
  json meta;
  auto archive = open_archive(path, meta);
  check_same_experiment(path, meta, config);
  load_algorithm_from(archive, path, algorithm);
  torch::Tensor rng_state;
  archive.read("torch_rng", rng_state);
  at::Generator generator = at::detail::getDefaultCPUGenerator();
  generator.set_state(rng_state);
  return TrainerState::from_json(meta.at("state"));
}

void load_algorithm(const std::string& path, const json& config, algos::Algorithm& algorithm) {
  json meta;
  auto archive = open_archive(path, meta);
  check_same_experiment(path, meta, config);
  load_algorithm_from(archive, path, algorithm);
}

}  // namespace utopia::runner
