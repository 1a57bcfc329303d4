// The run log: timestamped lines in RUN_DIR/log.txt, optionally echoed to stderr.
#pragma once

#include <memory>
#include <string>

#include "utopia/core/file_io.h"

namespace utopia {

class RunLog {
 public:
  RunLog() = default;
  RunLog(const std::string& path, bool echo_to_stderr);
  // Throws std::runtime_error naming log.txt when the line cannot be written.
  void info(const std::string& message);
  // Echo is turned off while a progress line owns stderr.
  void set_echo(bool echo) { echo_ = echo; }

 private:
  std::unique_ptr<AppendFile> file_;  // null: no file
  bool echo_ = false;
};

}  // namespace utopia
