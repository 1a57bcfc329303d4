// SIGINT/SIGTERM become a stop request that the trainer honours at the next batch
// boundary: it saves a checkpoint and returns, so the run can be resumed.
#pragma once

namespace utopia::runner {

void install_stop_handlers();
bool stop_requested();

}  // namespace utopia::runner
