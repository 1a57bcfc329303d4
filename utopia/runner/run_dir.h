// Run directories: where a run lives, and small JSON file helpers.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "utopia/core/checkpoint_file.h"

namespace utopia::runner {

// `out` when given (it must not hold a run already), else runs/<name>/seed<seed>-<UTC time>.
std::string make_run_dir(const std::string& name, uint64_t seed,
                         const std::optional<std::string>& out);

// Writes pretty JSON through a temporary file, fsync and a rename; every write checked,
// the old file untouched on failure (std::runtime_error naming the file).
void write_json_file(const std::string& path, const nlohmann::json& value);
nlohmann::json read_json_file(const std::string& path);

// One writer per run directory: an flock on RUN_DIR/.lock (which holds the owner's PID),
// released by the kernel when the process ends, so a killed run never leaves a stale
// lock. Throws UserError naming the holder's PID when another process has it.
class RunDirLock {
 public:
  explicit RunDirLock(const std::string& run_dir);
  ~RunDirLock();
  RunDirLock(const RunDirLock&) = delete;
  RunDirLock& operator=(const RunDirLock&) = delete;

 private:
  int fd_ = -1;
};

// The checkpoints in `run_dir`/checkpoints, oldest first; throws CheckpointError when there
// are none.
std::vector<CheckpointEntry> run_checkpoints(const std::string& run_dir);

// The checkpoint a `--checkpoint latest|PATH` option names in a run directory.
std::string resolve_checkpoint(const std::string& run_dir, const std::string& which);

}  // namespace utopia::runner
