#include "utopia/core/checkpoint_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <ostream>
#include <regex>
#include <set>
#include <streambuf>

#include <fmt/format.h>
#include <zlib.h>

#include "utopia/core/errors.h"

namespace utopia {

namespace fs = std::filesystem;

namespace {

constexpr char kMagic[8] = {'U', 'T', 'O', 'P', 'C', 'K', '0', '1'};
constexpr size_t kHeaderSize = sizeof(kMagic) + sizeof(uint64_t) + sizeof(uint32_t);

uint32_t crc32_of(const std::string& bytes) {
  uLong crc = crc32(0L, Z_NULL, 0);
  const auto* data = reinterpret_cast<const Bytef*>(bytes.data());
  size_t left = bytes.size();
  while (left > 0) {  // zlib takes uInt lengths
    uInt chunk = static_cast<uInt>(std::min<size_t>(left, 1u << 30));
    crc = crc32(crc, data, chunk);
    data += chunk;
    left -= chunk;
  }
  return static_cast<uint32_t>(crc);
}

void write_all(int fd, const char* data, size_t size, const std::string& path) {
  while (size > 0) {
    ssize_t n = ::write(fd, data, size);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw std::runtime_error(
          fmt::format("writing checkpoint \"{}\" failed: {}", path, std::strerror(errno)));
    }
    data += n;
    size -= static_cast<size_t>(n);
  }
}

// A stream buffer that writes to a file descriptor in 1 MiB blocks and keeps the
// CRC-32 and size of everything written. A write error (a full disk) is recorded and
// everything after it discarded, not thrown: the payload writer (LibTorch's archive)
// must run to its end, because an exception through it makes its writer's destructor
// write again and abort the process. The caller checks error() afterwards.
class CrcFileBuffer : public std::streambuf {
 public:
  CrcFileBuffer(int fd, std::string path) : fd_(fd), path_(std::move(path)), block_(1 << 20) {
    setp(block_.data(), block_.data() + block_.size());
  }
  uint32_t crc() const { return static_cast<uint32_t>(crc_); }
  uint64_t size() const { return size_; }
  const std::string& error() const { return error_; }  // empty while every write succeeded
  void drain() {
    const size_t n = static_cast<size_t>(pptr() - pbase());
    setp(block_.data(), block_.data() + block_.size());
    if (n == 0 || !error_.empty()) return;
    crc_ = crc32(crc_, reinterpret_cast<const Bytef*>(block_.data()), static_cast<uInt>(n));
    size_ += n;
    try {
      write_all(fd_, block_.data(), n, path_);
    } catch (const std::exception& e) {
      error_ = e.what();
    }
  }

 protected:
  int_type overflow(int_type c) override {
    drain();
    if (!traits_type::eq_int_type(c, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(c);
      pbump(1);
    }
    return traits_type::not_eof(c);
  }
  int sync() override {
    drain();
    return 0;
  }

 private:
  int fd_;
  std::string path_;
  std::vector<char> block_;
  uLong crc_ = crc32(0L, Z_NULL, 0);
  uint64_t size_ = 0;
  std::string error_;
};

void write_header(int fd, uint64_t size, uint32_t crc, const std::string& path) {
  char header[kHeaderSize];
  std::memcpy(header, kMagic, sizeof(kMagic));
  std::memcpy(header + sizeof(kMagic), &size, sizeof(size));
  std::memcpy(header + sizeof(kMagic) + sizeof(size), &crc, sizeof(crc));
  if (::lseek(fd, 0, SEEK_SET) != 0)
    throw std::runtime_error(
        fmt::format("seeking in \"{}\" failed: {}", path, std::strerror(errno)));
  write_all(fd, header, kHeaderSize, path);
}

}  // namespace

void write_checkpoint_file(const std::string& path, const std::string& payload) {
  write_checkpoint_file(path, [&](std::ostream& out) {
    out.write(payload.data(), static_cast<std::streamsize>(payload.size()));
  });
}

void write_checkpoint_file(const std::string& path,
                           const std::function<void(std::ostream&)>& write_payload) {
  fs::path target(path);
  fs::create_directories(target.parent_path());
  std::string tmp = path + ".tmp";
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error(
        fmt::format("cannot create checkpoint \"{}\": {}", tmp, std::strerror(errno)));
  try {
    // The header's place first; its size and CRC are known once the payload is out.
    write_header(fd, 0, 0, tmp);
    CrcFileBuffer buffer(fd, tmp);
    {
      std::ostream out(&buffer);
      out.exceptions(std::ios::badbit);
      write_payload(out);
      out.flush();
    }
    buffer.drain();
    if (!buffer.error().empty()) throw std::runtime_error(buffer.error());
    write_header(fd, buffer.size(), buffer.crc(), tmp);
    if (::fsync(fd) != 0)
      throw std::runtime_error(
          fmt::format("fsync of \"{}\" failed: {}", tmp, std::strerror(errno)));
  } catch (...) {
    ::close(fd);
    ::unlink(tmp.c_str());
    throw;
  }
  ::close(fd);
  fs::rename(tmp, target);
  int dir_fd = ::open(target.parent_path().c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dir_fd >= 0) {
    ::fsync(dir_fd);
    ::close(dir_fd);
  }
}

std::string read_checkpoint_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw CheckpointError(fmt::format("cannot open checkpoint \"{}\".", path));
  char header[kHeaderSize];
  in.read(header, kHeaderSize);
  if (in.gcount() != static_cast<std::streamsize>(kHeaderSize) ||
      std::memcmp(header, kMagic, sizeof(kMagic)) != 0)
    throw CheckpointError(fmt::format(
        "checkpoint \"{}\" is not a utopia checkpoint (bad header); refusing to load it.", path));
  uint64_t size = 0;
  uint32_t crc = 0;
  std::memcpy(&size, header + sizeof(kMagic), sizeof(size));
  std::memcpy(&crc, header + sizeof(kMagic) + sizeof(size), sizeof(crc));
  // The payload is read straight into its string: a large checkpoint is held once.
  const auto file_size = static_cast<uint64_t>(fs::file_size(path));
  const uint64_t payload_bytes = file_size - kHeaderSize;
  if (payload_bytes != size)
    throw CheckpointError(
        fmt::format("checkpoint \"{}\" is truncated or padded ({} payload bytes, header says {}); "
                    "refusing to load it.",
                    path, payload_bytes, size));
  std::string payload(static_cast<size_t>(size), '\0');
  in.read(payload.data(), static_cast<std::streamsize>(size));
  if (static_cast<uint64_t>(in.gcount()) != size)
    throw CheckpointError(fmt::format("checkpoint \"{}\" could not be read whole.", path));
  if (crc32_of(payload) != crc)
    throw CheckpointError(fmt::format(
        "checkpoint \"{}\" is corrupted (CRC-32 mismatch); refusing to load it.", path));
  return payload;
}

std::string checkpoint_path(const std::string& dir, int64_t env_steps) {
  return (fs::path(dir) / fmt::format("ckpt-{:012d}.utck", env_steps)).string();
}

std::vector<CheckpointEntry> list_checkpoints(const std::string& dir) {
  std::vector<CheckpointEntry> out;
  if (!fs::is_directory(dir)) return out;
  static const std::regex kName(R"(ckpt-(\d+)\.utck)");
  for (const auto& entry : fs::directory_iterator(dir)) {
    std::smatch m;
    std::string name = entry.path().filename().string();
    if (!std::regex_match(name, m, kName)) continue;
    // 19 digits at most: a longer number is no checkpoint this framework wrote.
    if (m[1].length() > 18)
      throw CheckpointError(fmt::format(
          "\"{}\" is not a checkpoint name this framework writes (its step count does not fit "
          "an integer); move it out of \"{}\".",
          entry.path().string(), dir));
    out.push_back({std::stoll(m[1]), entry.path().string()});
  }
  std::sort(out.begin(), out.end(),
            [](const auto& a, const auto& b) { return a.env_steps < b.env_steps; });
  return out;
}

std::string checkpoint_shard_path(const std::string& path, int rank) {
  const std::string suffix = ".utck";
  return path.substr(0, path.size() - suffix.size()) + fmt::format(".rank{}", rank) + suffix;
}

void prune_checkpoints(const std::string& dir, int keep, const std::vector<int64_t>& milestones) {
  auto all = list_checkpoints(dir);
  std::set<int64_t> kept;
  for (size_t i = 0; i < all.size(); ++i)
    if (i + static_cast<size_t>(keep) >= all.size()) kept.insert(all[i].env_steps);
  for (int64_t milestone : milestones) {
    auto first = std::find_if(all.begin(), all.end(),
                              [&](const CheckpointEntry& c) { return c.env_steps >= milestone; });
    if (first != all.end()) kept.insert(first->env_steps);
  }
  for (const CheckpointEntry& c : all)
    if (kept.count(c.env_steps) == 0) fs::remove(c.path);
  if (all.empty()) return;
  static const std::regex kShard(R"(ckpt-(\d{1,18})\.rank\d+\.utck)");
  for (const auto& entry : fs::directory_iterator(dir)) {
    std::smatch m;
    const std::string name = entry.path().filename().string();
    if (!std::regex_match(name, m, kShard)) continue;
    const int64_t steps = std::stoll(m[1]);
    if (kept.count(steps) == 0 && steps < all.back().env_steps) fs::remove(entry.path());
  }
}

}  // namespace utopia
