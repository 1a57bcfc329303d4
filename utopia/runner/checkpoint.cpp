#include "utopia/runner/checkpoint.h"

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

// What must match between a checkpoint and the run loading it.
json identity_of(json config) {
  config["train"].erase("env_steps");
  config.erase("name");
  config.erase("description");
  config.erase("log");
  return config;
}

json state_to_json(const TrainerState& s) {
  return {{"env_steps", s.env_steps},
          {"episodes", s.episodes},
          {"updates", s.updates},
          {"metrics_rows", s.metrics_rows},
          {"next_eval", s.next_eval},
          {"next_log", s.next_log},
          {"next_checkpoint", s.next_checkpoint},
          {"wall_seconds", s.wall_seconds},
          {"episode_counters", s.episode_counters},
          {"open_row", s.open_row},
          {"last_eval", s.last_eval},
          {"best_eval", s.best_eval}};
}

TrainerState state_from_json(const json& j) {
  TrainerState s;
  s.env_steps = j.at("env_steps").get<int64_t>();
  s.episodes = j.at("episodes").get<int64_t>();
  s.updates = j.at("updates").get<int64_t>();
  s.metrics_rows = j.at("metrics_rows").get<int64_t>();
  s.next_eval = j.at("next_eval").get<int64_t>();
  s.next_log = j.at("next_log").get<int64_t>();
  s.next_checkpoint = j.at("next_checkpoint").get<int64_t>();
  s.wall_seconds = j.at("wall_seconds").get<double>();
  s.episode_counters = j.at("episode_counters").get<std::vector<int64_t>>();
  s.open_row = j.at("open_row");
  s.last_eval = j.at("last_eval");
  s.best_eval = j.at("best_eval");
  return s;
}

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

}  // namespace

void save_checkpoint(const std::string& path, const json& config, const TrainerState& state,
                     const algos::Algorithm& algorithm) {
  torch::serialize::OutputArchive archive;
  json meta = {
      {"format_version", kFormatVersion}, {"config", config}, {"state", state_to_json(state)}};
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
  if (identity_of(meta.at("config")) != identity_of(config))
    throw CheckpointError(fmt::format(
        "checkpoint \"{}\" was written by a different experiment config; refusing to load it.",
        path));
  load_algorithm_from(archive, path, algorithm);
  torch::Tensor rng_state;
  archive.read("torch_rng", rng_state);
  at::Generator generator = at::detail::getDefaultCPUGenerator();
  generator.set_state(rng_state);
  return state_from_json(meta.at("state"));
}

void load_algorithm(const std::string& path, algos::Algorithm& algorithm) {
  json meta;
  auto archive = open_archive(path, meta);
  load_algorithm_from(archive, path, algorithm);
}

}  // namespace utopia::runner
