#include "utopia/runner/load_run.h"

#include <cstring>
#include <filesystem>

#include <fmt/format.h>
#include <torch/torch.h>

#include "utopia/core/errors.h"
#include "utopia/core/rng.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/run_dir.h"

namespace utopia::runner {

namespace fs = std::filesystem;

Experiment experiment_of_run(const std::string& run_dir) {
  fs::path config_path = fs::path(run_dir) / "config.json";
  if (!fs::exists(config_path))
    throw UserError(fmt::format("\"{}\" is not a run directory: it has no config.json.", run_dir));
  nlohmann::json config = read_json_file(config_path.string());
  return parse_experiment(config, config.value("name", "run"));
}

LoadedRun load_run(const std::string& run_dir, const std::string& which) {
  LoadedRun run;
  run.experiment = experiment_of_run(run_dir);
  const Experiment& x = run.experiment;
  run.checkpoint = resolve_checkpoint(run_dir, which);
  torch::set_num_threads(x.train.threads);
  run.spec = x.make_env()->spec();
  run.algorithm = x.make_algorithm(run.spec, derive_seed(x.train.seed, stream_id("algorithm")));
  load_algorithm(run.checkpoint, x.config, *run.algorithm);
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
