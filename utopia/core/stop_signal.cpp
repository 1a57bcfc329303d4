#include "utopia/core/stop_signal.h"

#include <signal.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <cstring>
#include <stdexcept>

namespace utopia {

namespace {

std::atomic<bool> g_stop{false};
std::atomic<bool> g_in_good_order{false};
std::atomic<int64_t> g_stop_ns{0};
constexpr int kMaxGroups = 256;
std::atomic<pid_t> g_groups[kMaxGroups];

static_assert(std::atomic<pid_t>::is_always_lock_free && std::atomic<int64_t>::is_always_lock_free,
              "the signal handlers need lock-free atomics");

int64_t monotonic_ns() {
  timespec t{};
  ::clock_gettime(CLOCK_MONOTONIC, &t);  // async-signal-safe
  return static_cast<int64_t>(t.tv_sec) * 1000000000 + t.tv_nsec;
}

void end_child_groups() {
  for (auto& g : g_groups) {
    pid_t group = g.load();
    if (group > 0) ::kill(-group, SIGKILL);
  }
}

void say(const char* text) { (void)!::write(STDERR_FILENO, text, std::strlen(text)); }

void on_stop_signal(int) {
  if (!g_stop.exchange(true)) {
    g_stop_ns.store(monotonic_ns());
    return;
  }
  // A second signal: stop now, taking the env children with us.
  end_child_groups();
  if (g_in_good_order.load()) {
    say("\nsecond signal: stopping now; the checkpoint was already saved.\n");
    ::_exit(kExitStopped);
  }
  say("\nsecond signal: stopped at once, nothing saved since the last complete checkpoint; "
      "resume continues from that one.\n");
  ::_exit(kExitStoppedAtOnce);
}

void on_fatal_signal(int signal) {
  end_child_groups();
  ::signal(signal, SIG_DFL);
  ::raise(signal);
}

}  // namespace

void install_stop_handlers() {
  struct sigaction stop {};
  stop.sa_handler = on_stop_signal;
  sigemptyset(&stop.sa_mask);
  sigaction(SIGINT, &stop, nullptr);
  sigaction(SIGTERM, &stop, nullptr);
  struct sigaction fatal {};
  fatal.sa_handler = on_fatal_signal;
  sigemptyset(&fatal.sa_mask);
  fatal.sa_flags = SA_RESETHAND;
  for (int s : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT}) sigaction(s, &fatal, nullptr);
  ::signal(SIGXFSZ, SIG_IGN);
}

bool stop_requested() { return g_stop.load(); }

double seconds_since_stop_request() {
  if (!g_stop.load()) return 0.0;
  return static_cast<double>(monotonic_ns() - g_stop_ns.load()) * 1e-9;
}

void mark_stop_in_good_order() { g_in_good_order.store(true); }

void request_stop_for_test() {
  g_stop_ns.store(monotonic_ns());
  g_stop.store(true);
}

void clear_stop_for_test() {
  g_stop.store(false);
  g_in_good_order.store(false);
}

void register_child_group(pid_t group) {
  for (auto& g : g_groups) {
    pid_t expected = 0;
    if (g.compare_exchange_strong(expected, group)) return;
  }
  throw std::runtime_error("more than 256 external-env children at once");
}

void forget_child_group(pid_t group) {
  for (auto& g : g_groups) {
    pid_t expected = group;
    if (g.compare_exchange_strong(expected, 0)) return;
  }
}

}  // namespace utopia
