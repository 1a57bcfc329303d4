#include "utopia/core/checkpoint_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <regex>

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

}  // namespace

void write_checkpoint_file(const std::string& path, const std::string& payload) {
  fs::path target(path);
  fs::create_directories(target.parent_path());
  std::string tmp = path + ".tmp";
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    throw std::runtime_error(
        fmt::format("cannot create checkpoint \"{}\": {}", tmp, std::strerror(errno)));
  try {
    char header[kHeaderSize];
    uint64_t size = payload.size();
    uint32_t crc = crc32_of(payload);
    std::memcpy(header, kMagic, sizeof(kMagic));
    std::memcpy(header + sizeof(kMagic), &size, sizeof(size));
    std::memcpy(header + sizeof(kMagic) + sizeof(size), &crc, sizeof(crc));
    write_all(fd, header, kHeaderSize, tmp);
    write_all(fd, payload.data(), payload.size(), tmp);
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
  std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (bytes.size() < kHeaderSize || std::memcmp(bytes.data(), kMagic, sizeof(kMagic)) != 0)
    throw CheckpointError(fmt::format(
        "checkpoint \"{}\" is not a utopia checkpoint (bad header); refusing to load it.", path));
  uint64_t size = 0;
  uint32_t crc = 0;
  std::memcpy(&size, bytes.data() + sizeof(kMagic), sizeof(size));
  std::memcpy(&crc, bytes.data() + sizeof(kMagic) + sizeof(size), sizeof(crc));
  if (bytes.size() - kHeaderSize != size)
    throw CheckpointError(
        fmt::format("checkpoint \"{}\" is truncated or padded ({} payload bytes, header says {}); "
                    "refusing to load it.",
                    path, bytes.size() - kHeaderSize, size));
  std::string payload = bytes.substr(kHeaderSize);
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
    if (std::regex_match(name, m, kName)) out.push_back({std::stoll(m[1]), entry.path().string()});
  }
  std::sort(out.begin(), out.end(),
            [](const auto& a, const auto& b) { return a.env_steps < b.env_steps; });
  return out;
}

void prune_checkpoints(const std::string& dir, int keep) {
  auto all = list_checkpoints(dir);
  for (size_t i = 0; i + static_cast<size_t>(keep) < all.size(); ++i) fs::remove(all[i].path);
}

}  // namespace utopia
