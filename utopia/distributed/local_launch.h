// `utopia run|resume ... --nproc N`: starts N ranks of the same command on this machine,
// as torchrun would (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR=127.0.0.1 and a free
// MASTER_PORT in each one's environment), and waits for all of them.
//
// Each rank runs in its own process group, so a terminal's Ctrl-C reaches the launcher
// alone, which passes every stop signal on to each rank (a first one stops them at the
// next batch with a checkpoint, a second at once); a rank whose launcher dies is sent
// SIGTERM by the kernel.
#pragma once

#include <string>
#include <vector>

namespace utopia::distributed {

struct RankExit {
  int rank = 0;
  int exit_code = 0;  // when it exited
  int signal = 0;     // when a signal ended it (0: it exited)
};

// `command` is the program and its arguments (without --nproc). Returns how each rank
// ended, in rank order. Throws std::runtime_error when a rank cannot be started.
std::vector<RankExit> run_local_ranks(int nproc, const std::vector<std::string>& command);

// A TCP port on 127.0.0.1 that nothing listens on now.
int free_local_port();

}  // namespace utopia::distributed
