#include "utopia/distributed/local_launch.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <stdexcept>
#include <string>
#include <thread>

#include <fmt/format.h>

#include "utopia/core/stop_signal.h"

namespace utopia::distributed {

int free_local_port() {
  const int fd = socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0) throw std::runtime_error(fmt::format("socket(): {}", std::strerror(errno)));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof(addr);
  if (bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0 ||
      getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) != 0) {
    const std::string why = std::strerror(errno);
    close(fd);
    throw std::runtime_error("no free TCP port on 127.0.0.1: " + why);
  }
  close(fd);
  return ntohs(addr.sin_port);
}

std::vector<RankExit> run_local_ranks(int nproc, const std::vector<std::string>& command) {
  const int port = free_local_port();
  const pid_t launcher = getpid();
  std::vector<pid_t> pids;
  for (int r = 0; r < nproc; ++r) {
    const pid_t pid = fork();
    if (pid < 0) throw std::runtime_error(fmt::format("fork(): {}", std::strerror(errno)));
    if (pid == 0) {
      setpgid(0, 0);
      prctl(PR_SET_PDEATHSIG, SIGTERM);
      if (getppid() != launcher) _exit(kExitStopped);  // the launcher is already gone
      setenv("RANK", std::to_string(r).c_str(), 1);
      setenv("LOCAL_RANK", std::to_string(r).c_str(), 1);
      setenv("WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      setenv("MASTER_ADDR", "127.0.0.1", 1);
      setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      std::vector<char*> argv;
      for (const auto& a : command) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      execv("/proc/self/exe", argv.data());
      std::fprintf(stderr, "error: rank %d could not start: %s\n", r, std::strerror(errno));
      _exit(kExitFailed);
    }
    setpgid(pid, pid);          // also here: no race with the child's own call
    register_child_group(pid);  // a second signal or a crash of the launcher ends it
    pids.push_back(pid);
  }
  std::vector<RankExit> exits(static_cast<size_t>(nproc));
  int running = nproc;
  bool forwarded = false;
  while (running > 0) {
    if (stop_requested() && !forwarded) {
      for (pid_t pid : pids)
        if (pid > 0) kill(pid, SIGTERM);
      forwarded = true;
    }
    int status = 0;
    const pid_t done = waitpid(-1, &status, WNOHANG);
    if (done <= 0) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
      continue;
    }
    for (int r = 0; r < nproc; ++r) {
      if (pids[static_cast<size_t>(r)] != done) continue;
      RankExit& e = exits[static_cast<size_t>(r)];
      e.rank = r;
      if (WIFEXITED(status)) e.exit_code = WEXITSTATUS(status);
      if (WIFSIGNALED(status)) e.signal = WTERMSIG(status);
      forget_child_group(done);
      pids[static_cast<size_t>(r)] = -1;
      --running;
    }
  }
  return exits;
}

}  // namespace utopia::distributed
