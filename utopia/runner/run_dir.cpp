#include "utopia/runner/run_dir.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>

#include <fmt/format.h>

#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"
#include "utopia/core/file_io.h"

namespace utopia::runner {

namespace fs = std::filesystem;

std::string make_run_dir(const std::string& name, uint64_t seed,
                         const std::optional<std::string>& out) {
  fs::path dir;
  if (out) {
    dir = *out;
    if (fs::exists(dir) && !fs::is_directory(dir))
      throw UserError(fmt::format("--out \"{}\" is a file, not a directory.", dir.string()));
    if (fs::exists(dir / "config.json") ||
        !list_checkpoints((dir / "checkpoints").string()).empty())
      throw UserError(
          fmt::format("run directory \"{}\" already holds a run; resume it with utopia resume {} "
                      "or choose another --out.",
                      dir.string(), dir.string()));
  } else {
    std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
    char stamp[32];
    std::strftime(stamp, sizeof(stamp), "%Y%m%d-%H%M%S", std::gmtime(&now));
    dir = fs::path("runs") / name / fmt::format("seed{}-{}", seed, stamp);
    for (int i = 2; fs::exists(dir); ++i)
      dir = fs::path("runs") / name / fmt::format("seed{}-{}-{}", seed, stamp, i);
  }
  fs::create_directories(dir);
  return dir.string();
}

RunDirLock::RunDirLock(const std::string& run_dir) {
  const std::string path = (fs::path(run_dir) / ".lock").string();
  fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (fd_ < 0) throw UserError(fmt::format("cannot open \"{}\": {}", path, std::strerror(errno)));
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const int error = errno;
    char pid[32] = {0};
    const ssize_t n = ::pread(fd_, pid, sizeof(pid) - 1, 0);
    ::close(fd_);
    fd_ = -1;
    if (error == EWOULDBLOCK)
      throw UserError(fmt::format(
          "run directory \"{}\" is in use by process {} (a utopia run or resume); wait for it to "
          "end or stop it first.",
          run_dir, n > 0 ? std::string(pid, static_cast<size_t>(n)) : "?"));
    throw UserError(fmt::format("cannot lock \"{}\": {}", path, std::strerror(error)));
  }
  const std::string own = std::to_string(::getpid());
  if (::ftruncate(fd_, 0) != 0 || ::pwrite(fd_, own.data(), own.size(), 0) < 0) {
    // The lock holds without the PID; a refused process then names it "?".
  }
}

RunDirLock::~RunDirLock() {
  if (fd_ >= 0) ::close(fd_);  // releases the flock
}

void write_json_file(const std::string& path, const nlohmann::json& value) {
  write_file_atomically(path, value.dump(2) + '\n');
}

nlohmann::json read_json_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw UserError(fmt::format("cannot open \"{}\".", path));
  try {
    return nlohmann::json::parse(in);
  } catch (const nlohmann::json::parse_error& e) {
    throw UserError(fmt::format("\"{}\" is not valid JSON: {}", path, e.what()));
  }
}

std::string resolve_checkpoint(const std::string& run_dir, const std::string& which) {
  if (which != "latest") {
    if (!fs::exists(which))
      throw CheckpointError(fmt::format("checkpoint \"{}\" does not exist.", which));
    return which;
  }
  return run_checkpoints(run_dir).back().path;
}

std::vector<CheckpointEntry> run_checkpoints(const std::string& run_dir) {
  auto all = list_checkpoints((fs::path(run_dir) / "checkpoints").string());
  if (all.empty())
    throw CheckpointError(fmt::format("run directory \"{}\" has no checkpoint.", run_dir));
  return all;
}

}  // namespace utopia::runner
