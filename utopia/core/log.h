// The run log: timestamped lines in RUN_DIR/log.txt, optionally echoed to stderr.
#pragma once

#include <fstream>
#include <string>

namespace utopia {

class RunLog {
 public:
  RunLog() = default;
  RunLog(const std::string& path, bool echo_to_stderr);
  void info(const std::string& message);
  // Echo is turned off while a progress line owns stderr.
  void set_echo(bool echo) { echo_ = echo; }

 private:
  std::ofstream file_;
  bool echo_ = false;
};

}  // namespace utopia
