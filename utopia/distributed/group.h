// A data-parallel group of processes (ranks) on PyTorch's own distributed layer, c10d:
// a TCPStore for the rendezvous and small messages (hosted by rank 0 at MASTER_ADDR:
// MASTER_PORT), ProcessGroupGloo for the collectives. Launched as PyTorch users launch:
// the environment variables torchrun and Slurm's srun set (see world_from_environment).
//
// A failed or timed-out collective throws DistributedError naming the ranks (and hosts)
// that stopped answering: each survivor reports itself in the store and names the
// ranks that have not reported within a few seconds.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <torch/types.h>

namespace utopia::distributed {

// A collective that failed: a peer died, hung past the timeout, or disagreed.
class DistributedError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct WorldInfo {
  int rank = 0;
  int size = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
};

// torchrun's variables RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT; in an
// srun step without them (SLURM_STEP_ID set), SLURM_PROCID, SLURM_NTASKS and
// SLURM_LOCALID stand in for the first three. nullopt otherwise (one process: a batch
// script's SLURM_NTASKS alone makes no ranks). Throws UserError for a malformed value,
// naming the variable.
std::optional<WorldInfo> world_from_environment();

// Time and traffic of a group's collectives (for the cost figures of a run's summary).
struct CollectiveStats {
  int64_t calls = 0;
  int64_t bytes = 0;   // of this rank's tensors (an allreduce of B bytes moves ~2B per rank)
  double seconds = 0;  // waiting in them, on this rank
};

struct GroupOptions {
  // How long a collective (and the rendezvous) waits for the slowest rank before it
  // fails. Covers rank 0's evaluations and checkpoints, which the others wait out.
  std::chrono::milliseconds timeout{std::chrono::seconds(300)};
};

class Group {
 public:
  // Blocks until all `world.size` ranks have joined (or the timeout passes).
  Group(const WorldInfo& world, const GroupOptions& options);
  ~Group();
  Group(const Group&) = delete;
  Group& operator=(const Group&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }
  // "host (pid N)" of every rank, exchanged at the rendezvous.
  const std::vector<std::string>& members() const { return members_; }
  const std::chrono::milliseconds& timeout() const { return timeout_; }
  // Every collective, and (a part of them) the gradient averages.
  const CollectiveStats& all_stats() const { return all_; }
  CollectiveStats& gradient_stats() { return gradients_; }

  // In place, over all ranks (CPU, contiguous, float32/float64/int64).
  void allreduce_sum(std::vector<torch::Tensor>& tensors);
  void allreduce_max(torch::Tensor& tensor);
  void allreduce_min(torch::Tensor& tensor);
  double sum(double value);
  int64_t sum(int64_t value);
  int64_t max(int64_t value);
  int64_t min(int64_t value);
  // Rank `root`'s values into every rank's tensors, in place.
  void broadcast(std::vector<torch::Tensor>& tensors, int root = 0);
  // Every rank's string, in rank order (through the store; for small messages).
  std::vector<std::string> allgather(const std::string& mine);
  void barrier();

 private:
  struct Impl;
  [[noreturn]] void fail(const std::string& what, const std::exception& e);
  template <typename F>
  void guarded(const std::string& what, F&& f);
  void ring_sum(torch::Tensor& tensor);  // in place, contiguous

  int rank_ = 0, size_ = 1;
  std::chrono::milliseconds timeout_;
  std::vector<std::string> members_;
  int64_t gathers_ = 0;  // sequence number of allgather keys in the store
  int64_t rings_ = 0;    // sequence number of ring sums (their tags)
  CollectiveStats all_, gradients_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace utopia::distributed
