#include "utopia/runner/stop_signal.h"

#include <atomic>
#include <csignal>

namespace utopia::runner {

namespace {
std::atomic<bool> g_stop{false};

void on_signal(int signal) {
  if (g_stop.exchange(true)) {
    // A second signal while stopping: give up waiting, restore the default and re-raise.
    std::signal(signal, SIG_DFL);
    std::raise(signal);
  }
}
}  // namespace

void install_stop_handlers() {
  struct sigaction action {};
  action.sa_handler = on_signal;
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

bool stop_requested() { return g_stop.load(); }

}  // namespace utopia::runner
