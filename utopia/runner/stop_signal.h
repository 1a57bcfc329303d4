// SIGINT/SIGTERM become a stop request that the trainer honours at the next batch
// boundary: it saves a checkpoint and returns, so the run can be resumed.
#pragma once

namespace utopia::runner {

void install_stop_handlers();
bool stop_requested();
void request_stop();
void clear_stop_request();
// The signal that asked to stop (0 when none, or when request_stop() was called).
int stop_signal_number();

}  // namespace utopia::runner
