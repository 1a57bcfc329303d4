#include "utopia/runner/load_run.h"

#include <algorithm>
#include <cstring>
#include <filesystem>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <torch/torch.h>

#include "utopia/core/errors.h"
#include "utopia/core/experiment_file.h"
#include "utopia/core/rng.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/run_dir.h"

namespace utopia::runner {

namespace fs = std::filesystem;

namespace {
nlohmann::json config_of_run(const std::string& run_dir) {
  fs::path config_path = fs::path(run_dir) / "config.json";
  if (!fs::exists(config_path))
    throw UserError(fmt::format("\"{}\" is not a run directory: it has no config.json.", run_dir));
  return read_json_file(config_path.string());
}
}  // namespace

Experiment experiment_of_run(const std::string& run_dir) {
  const nlohmann::json config = config_of_run(run_dir);
  return parse_experiment(config, config.value("name", "run"));
}

const std::vector<std::string>& acting_only_keys() {
  static const std::vector<std::string> keys = {"algo.behaviour.greedy_noise",
                                                "algo.behaviour.greedy_weights"};
  return keys;
}

LoadedRun load_run(const std::string& run_dir, const std::string& which,
                   const std::vector<std::string>& acting_overrides) {
  nlohmann::json config = config_of_run(run_dir);
  const std::string name = config.value("name", "run");
  const nlohmann::json trained = config;
  const auto& allowed = acting_only_keys();
  for (const std::string& assignment : acting_overrides) {
    const std::string key = assignment.substr(0, assignment.find('='));
    if (std::find(allowed.begin(), allowed.end(), key) == allowed.end())
      throw UserError(fmt::format(
          "--set {}: {} is part of what the saved policy learned; a saved run's readers may "
          "set only how it acts ({}).",
          assignment, key, fmt::join(allowed, ", ")));
    apply_override(config, assignment);
  }
  LoadedRun run;
  run.experiment = parse_experiment(config, name);
  const Experiment& x = run.experiment;
  run.checkpoint = resolve_checkpoint(run_dir, which);
  torch::set_num_threads(x.train.threads);
  run.spec = x.make_env()->spec();
  run.algorithm = x.make_algorithm(run.spec, derive_seed(x.train.seed, stream_id("algorithm")));
  // The checkpoint must match the config it was trained with, not the acting overrides.
  const nlohmann::json trained_config =
      acting_overrides.empty() ? x.config : parse_experiment(trained, name).config;
  load_algorithm(run.checkpoint, trained_config, *run.algorithm);
  return run;
}

uint64_t parameter_digest(const std::vector<float>& parameters) {
  uint64_t hash = 0xcbf29ce484222325ULL;
  const auto* bytes = reinterpret_cast<const unsigned char*>(parameters.data());
  for (size_t i = 0; i < parameters.size() * sizeof(float); ++i) {
    hash ^= bytes[i];
    hash *= 0x100000001b3ULL;
  }
  return hash;
}

}  // namespace utopia::runner
