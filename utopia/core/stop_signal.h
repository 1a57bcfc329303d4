// SIGINT/SIGTERM become a stop request that the trainer honours at the next batch
// boundary (it saves a checkpoint and returns, so the run can be resumed) and that ends
// waits on external envs that do not answer. A second signal stops at once. Either way,
// and on a crash, the process groups of external-env children are ended with the
// process, so nothing they started (StarCraft II) outlives utopia.
#pragma once

#include <sys/types.h>

namespace utopia {

// Exit codes the CLI returns; README lists them.
constexpr int kExitOk = 0;
constexpr int kExitFailed = 1;
constexpr int kExitBadInput = 2;
// A second signal before the stop was in good order: whatever was being saved may be
// missing; the run resumes from its last complete checkpoint.
constexpr int kExitStoppedAtOnce = 3;
// Stopped by a signal in good order: every file complete, children ended; the message
// names the checkpoint that resume continues from.
constexpr int kExitStopped = 130;

// Installs the handlers for SIGINT and SIGTERM, ends child groups on SIGSEGV, SIGBUS,
// SIGFPE, SIGILL and SIGABRT before dying of them, and ignores SIGXFSZ (a write over a
// file-size limit then fails with EFBIG and is reported like a full disk).
void install_stop_handlers();
bool stop_requested();
// Seconds since the first stop signal (0 if none).
double seconds_since_stop_request();
// The stop is in good order (the state is saved): a second signal now exits with
// kExitStopped instead of kExitStoppedAtOnce.
void mark_stop_in_good_order();
// For tests: as if a stop signal had arrived, or none.
void request_stop_for_test();
void clear_stop_for_test();

// Process groups (of external-env children) to end with SIGKILL on a second signal or a
// crash. At most 256 at once; registering more throws std::runtime_error.
void register_child_group(pid_t group);
void forget_child_group(pid_t group);

}  // namespace utopia
