// The on-disk frame of a checkpoint: magic, payload size, CRC-32, payload.
// Writes are atomic (temporary file, fsync, rename, fsync of the directory), so a
// crash leaves either the old set of checkpoints or the new one, never half a file.
#pragma once

#include <cstdint>
#include <functional>
#include <iosfwd>
#include <string>
#include <vector>

namespace utopia {

void write_checkpoint_file(const std::string& path, const std::string& payload);
// The same, with the payload streamed by `write_payload` straight into the file (its
// size and CRC computed on the way), so a large replay buffer is never held twice.
void write_checkpoint_file(const std::string& path,
                           const std::function<void(std::ostream&)>& write_payload);

// Returns the payload; throws CheckpointError naming the file if it is missing,
// truncated, has a wrong magic or fails its checksum.
std::string read_checkpoint_file(const std::string& path);

struct CheckpointEntry {
  int64_t env_steps = 0;
  std::string path;
};

// Checkpoints named ckpt-<env_steps>.utck in `dir`, oldest first.
std::vector<CheckpointEntry> list_checkpoints(const std::string& dir);
std::string checkpoint_path(const std::string& dir, int64_t env_steps);
// The shard of rank `rank` > 0 beside a data-parallel run's checkpoint `path` (which is
// rank 0's, written after every other shard): ckpt-<env_steps>.rank<R>.utck.
std::string checkpoint_shard_path(const std::string& path, int rank);
// Deletes all but the newest `keep` checkpoints and the earliest one at or past each of
// `milestones` (env steps), with their shards, and the shards of checkpoints never
// completed that are older than the newest one.
void prune_checkpoints(const std::string& dir, int keep,
                       const std::vector<int64_t>& milestones = {});

}  // namespace utopia
