#include "utopia/core/log.h"

#include <chrono>
#include <cstdio>
#include <ctime>

#include <fmt/format.h>

namespace utopia {

RunLog::RunLog(const std::string& path, bool echo_to_stderr)
    : file_(std::make_unique<AppendFile>(path)), echo_(echo_to_stderr) {}

void RunLog::info(const std::string& message) {
  std::time_t now = std::chrono::system_clock::to_time_t(std::chrono::system_clock::now());
  char stamp[32];
  std::strftime(stamp, sizeof(stamp), "%Y-%m-%d %H:%M:%S", std::gmtime(&now));
  if (echo_) std::fprintf(stderr, "%s\n", message.c_str());
  if (file_) file_->write(fmt::format("{}  {}\n", stamp, message));
}

}  // namespace utopia
