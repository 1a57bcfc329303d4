#include "utopia/runner/fork.h"

#include <filesystem>

#include <fmt/format.h>
#include <fmt/ranges.h>

#include "utopia/core/errors.h"
#include "utopia/core/experiment_file.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/load_run.h"
#include "utopia/runner/run_dir.h"

namespace utopia::runner {

namespace fs = std::filesystem;

const std::vector<std::string>& fork_fixed_keys() {
  static const std::vector<std::string> keys = {"env", "train.seed", "train.num_envs"};
  return keys;
}

namespace {

bool is_fixed(const std::string& key) {
  for (const std::string& fixed : fork_fixed_keys())
    if (key == fixed || key.rfind(fixed + ".", 0) == 0) return true;
  return false;
}

}  // namespace

PreparedFork prepare_fork(const ForkRequest& request) {
  const Experiment source = experiment_of_run(request.source_run);
  nlohmann::json config = source.config;
  for (const std::string& assignment : request.overrides) {
    const std::string key = assignment.substr(0, assignment.find('='));
    if (is_fixed(key))
      throw UserError(fmt::format(
          "--set {}: a fork continues the source run's episodes, whose seeds {} fix; start a "
          "new run (utopia run) to change them.",
          assignment, fmt::join(fork_fixed_keys(), ", ")));
    apply_override(config, assignment);
  }
  PreparedFork fork;
  fork.experiment = parse_experiment(config, source.name);
  fork.source = {resolve_checkpoint(request.source_run, request.checkpoint), source.config};
  {
    // A checkpoint that does not fit the fork's networks fails here, before the run
    // directory exists (the trainer loads it again). The seed is immaterial: every
    // parameter is overwritten.
    const Experiment& x = fork.experiment;
    auto algorithm = x.make_algorithm(x.make_env()->spec(), 0);
    load_algorithm(fork.source.checkpoint, fork.source.config, *algorithm);
  }
  fork.run_dir = make_run_dir(fork.experiment.name, fork.experiment.train.seed, request.out);
  for (const char* file : {"metrics.jsonl", "metrics.csv"}) {
    const fs::path from = fs::path(request.source_run) / file;
    if (fs::exists(from))
      fs::copy_file(from, fs::path(fork.run_dir) / file, fs::copy_options::overwrite_existing);
  }
  write_json_file((fs::path(fork.run_dir) / "fork.json").string(),
                  {{"source_run", fs::absolute(request.source_run).lexically_normal().string()},
                   {"checkpoint", fs::absolute(fork.source.checkpoint).lexically_normal().string()},
                   {"overrides", request.overrides}});
  return fork;
}

}  // namespace utopia::runner
