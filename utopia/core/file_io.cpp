#include "utopia/core/file_io.h"

#include <fcntl.h>
#include <sys/types.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include <fmt/format.h>

#include "utopia/core/errors.h"

namespace utopia {

namespace {

// A directory the user made read-only is bad input (exit 2); a full disk is not.
[[noreturn]] void throw_write_error(const std::string& what, const std::string& path, int error) {
  const std::string message = fmt::format("{} \"{}\" failed: {}", what, path, std::strerror(error));
  if (error == EACCES || error == EPERM || error == EROFS) throw UserError(message);
  throw std::runtime_error(message);
}

// Writes all of `text` to `fd`; returns 0 or the errno of the failure.
int write_all(int fd, const std::string& text) {
  const char* p = text.data();
  size_t left = text.size();
  while (left > 0) {
    const ssize_t n = ::write(fd, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      return errno;
    }
    p += n;
    left -= static_cast<size_t>(n);
  }
  return 0;
}

}  // namespace

void write_file_atomically(const std::string& path, const std::string& contents) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw_write_error("creating", tmp, errno);
  int error = write_all(fd, contents);
  if (error == 0 && ::fsync(fd) != 0) error = errno;
  if (::close(fd) != 0 && error == 0) error = errno;
  if (error != 0) {
    ::unlink(tmp.c_str());
    throw_write_error("writing", tmp, error);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    error = errno;
    ::unlink(tmp.c_str());
    throw_write_error("renaming to", path, error);
  }
}

AppendFile::AppendFile(std::string path) : path_(std::move(path)) {
  fd_ = ::open(path_.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) throw_write_error("opening", path_, errno);
}

AppendFile::~AppendFile() {
  if (fd_ >= 0) ::close(fd_);
}

void AppendFile::write(const std::string& text) {
  const off_t before = ::lseek(fd_, 0, SEEK_END);
  if (const int error = write_all(fd_, text); error != 0) {
    if (before >= 0 && ::ftruncate(fd_, before) != 0) {
      // The partial line stays; a resumed run cuts the file to its checkpoint's rows.
    }
    throw_write_error("writing", path_, error);
  }
}

}  // namespace utopia
