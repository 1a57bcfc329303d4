// Reading a finished or interrupted run back: its experiment (config.json) and its
// algorithm with the parameters of one checkpoint. The one place `eval`, `digest`,
// `inspect-filter` and `render` build a run's algorithm, so they all build it alike.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "envs/env.h"
#include "utopia/algos/algorithm.h"
#include "utopia/runner/experiment.h"

namespace utopia::runner {

// The experiment of a run directory. Throws UserError when it has no config.json.
Experiment experiment_of_run(const std::string& run_dir);

struct LoadedRun {
  Experiment experiment;
  envs::EnvSpec spec;
  std::unique_ptr<algos::Algorithm> algorithm;
  std::string checkpoint;  // the file its state came from
};

// The keys a reader of a saved policy may override (`utopia eval --set`): they change how
// the policy acts, not what it learned, so the checkpoint still fits.
const std::vector<std::string>& acting_only_keys();

// The run's algorithm (built as training built it: same seed stream, LibTorch's thread
// count from the config) with the state of `which` ("latest" or a checkpoint path).
// `acting_overrides` (PATH=VALUE) set acting-only keys first; the checkpoint is checked
// against the config it was trained with. Throws UserError naming a key that is not
// acting-only, and UserError / CheckpointError naming the file.
LoadedRun load_run(const std::string& run_dir, const std::string& which = "latest",
                   const std::vector<std::string>& acting_overrides = {});

// 64-bit FNV-1a of the parameters' bytes: equal digests mean bit-identical parameters.
uint64_t parameter_digest(const std::vector<float>& parameters);

}  // namespace utopia::runner
