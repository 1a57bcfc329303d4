// Forking a run (`utopia fork`): a new run that starts from one of another run's
// checkpoints with part of its config changed, e.g. to try a late-training setting from
// a shared state without paying again for the steps before it.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "utopia/runner/experiment.h"
#include "utopia/runner/trainer.h"

namespace utopia::runner {

struct ForkRequest {
  std::string source_run;              // the run directory to fork
  std::string checkpoint = "latest";   // "latest", or a checkpoint file of that run
  std::vector<std::string> overrides;  // PATH=VALUE, as `utopia run --set`
  std::optional<std::string> out;      // the fork's run directory (default as `run`'s)
};

struct PreparedFork {
  Experiment experiment;  // the source run's config with the overrides
  std::string run_dir;
  ForkSource source;
};

// The config keys (with everything under them) a fork keeps: they fix the episodes'
// seeds, which the checkpoint's episode counters index.
const std::vector<std::string>& fork_fixed_keys();

// Checks the fork before anything is written: no override of a fixed key (UserError), a
// valid config (ConfigError), and the checkpoint, written by the source run's config,
// loading into the fork's algorithm (CheckpointError, e.g. when an override changes a
// network's shape). Then makes the run directory and copies the source's metrics files
// into it (the trainer cuts them to the checkpoint's rows), and writes fork.json: the
// source run, the checkpoint and the overrides.
PreparedFork prepare_fork(const ForkRequest& request);

}  // namespace utopia::runner
