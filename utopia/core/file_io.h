// Writing files so that nothing is lost: every write and close is checked, and a failure
// (a full disk, a file-size limit, a read-only directory) throws an error naming the
// file and the system's reason: UserError where permissions forbid it, else
// std::runtime_error. Files are opened close-on-exec, so child processes
// (external envs) never hold them.
#pragma once

#include <string>

namespace utopia {

// Replaces `path` with `contents` through `path.tmp`, fsync and rename: the old file stays
// whole until the new one is. On failure the temporary file is removed and the old file
// is untouched. Throws std::runtime_error.
void write_file_atomically(const std::string& path, const std::string& contents);

// A file opened for appending (created when absent). Throws std::runtime_error naming
// the file when it cannot be opened or a write fails.
class AppendFile {
 public:
  explicit AppendFile(std::string path);
  ~AppendFile();
  AppendFile(const AppendFile&) = delete;
  AppendFile& operator=(const AppendFile&) = delete;

  // All of `text` or, on failure, nothing (the file is cut back to its size before).
  void write(const std::string& text);
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  int fd_ = -1;
};

}  // namespace utopia
