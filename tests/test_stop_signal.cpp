// Exit codes after signals, each in a forked process: a second signal before the stop
// is in good order exits kExitStoppedAtOnce, after it kExitStopped, and either way the
// registered child groups are ended.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <string>

#include <catch2/catch.hpp>

#include "utopia/core/stop_signal.h"

namespace {

// Forks a process that installs the handlers, runs `before_signals`, then gets SIGTERM
// twice; returns its wait status.
template <typename Before>
int status_after_two_signals(Before before_signals) {
  pid_t pid = ::fork();
  if (pid == 0) {
    utopia::install_stop_handlers();
    before_signals();
    ::raise(SIGTERM);
    if (!utopia::stop_requested()) ::_exit(90);  // the first signal must only request
    ::raise(SIGTERM);
    ::_exit(91);  // not reached: the second signal exits
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  return status;
}

pid_t start_sleeper_group() {
  pid_t pid = ::fork();
  if (pid == 0) {
    ::setpgid(0, 0);
    ::execlp("sleep", "sleep", "60", static_cast<char*>(nullptr));
    ::_exit(127);
  }
  ::setpgid(pid, pid);
  return pid;
}

// Gone, or a zombie left for whoever reaps orphans, within 5 s.
bool ended_within_5s(pid_t pid) {
  for (int i = 0; i < 250; ++i) {
    FILE* stat = std::fopen(("/proc/" + std::to_string(pid) + "/stat").c_str(), "r");
    if (stat == nullptr) return true;
    char state = '?';
    (void)!std::fscanf(stat, "%*d %*s %c", &state);
    std::fclose(stat);
    if (state == 'Z') return true;
    ::usleep(20000);
  }
  return false;
}

}  // namespace

TEST_CASE("a second signal before the stop is in good order exits 3", "[signals]") {
  int status = status_after_two_signals([] {});
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == utopia::kExitStoppedAtOnce);
}

TEST_CASE("a second signal after the state is saved exits 130", "[signals]") {
  int status = status_after_two_signals([] { utopia::mark_stop_in_good_order(); });
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == utopia::kExitStopped);
}

// Forks a process that installs the handlers, starts a `sleep` in its own group,
// registers it and then runs `ending` (which must end the process); returns the wait
// status, with the sleeper's PID in `sleeper`.
template <typename Ending>
int status_with_registered_sleeper(Ending ending, pid_t& sleeper) {
  int pipe_fds[2];
  REQUIRE(::pipe(pipe_fds) == 0);
  pid_t pid = ::fork();
  if (pid == 0) {
    utopia::install_stop_handlers();
    pid_t child = start_sleeper_group();
    utopia::register_child_group(child);
    (void)!::write(pipe_fds[1], &child, sizeof child);
    ending();
    ::_exit(91);  // not reached
  }
  REQUIRE(::read(pipe_fds[0], &sleeper, sizeof sleeper) == sizeof sleeper);
  ::close(pipe_fds[0]);
  ::close(pipe_fds[1]);
  int status = 0;
  ::waitpid(pid, &status, 0);
  return status;
}

TEST_CASE("a second signal ends the registered child groups", "[signals]") {
  pid_t sleeper = 0;
  int status = status_with_registered_sleeper(
      [] {
        ::raise(SIGTERM);
        ::raise(SIGTERM);
      },
      sleeper);
  REQUIRE(WIFEXITED(status));
  REQUIRE(WEXITSTATUS(status) == utopia::kExitStoppedAtOnce);
  // The sleeper was the forked process's child: now an orphan, killed by SIGKILL.
  REQUIRE(ended_within_5s(sleeper));
}

TEST_CASE("a crash ends the registered child groups before dying of its signal", "[signals]") {
  pid_t sleeper = 0;
  int status = status_with_registered_sleeper([] { ::raise(SIGABRT); }, sleeper);
  REQUIRE(WIFSIGNALED(status));
  REQUIRE(WTERMSIG(status) == SIGABRT);
  REQUIRE(ended_within_5s(sleeper));
}
