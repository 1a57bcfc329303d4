#include "utopia/runner/run_dir.h"

#include <chrono>
#include <ctime>
#include <filesystem>
#include <fstream>

#include <fmt/format.h>

#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"

namespace utopia::runner {

namespace fs = std::filesystem;

std::string make_run_dir(const std::string& name, uint64_t seed,
                         const std::optional<std::string>& out) {
  fs::path dir;
  if (out) {
    dir = *out;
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

void write_json_file(const std::string& path, const nlohmann::json& value) {
  std::string tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::trunc);
    if (!out) throw std::runtime_error(fmt::format("cannot write \"{}\".", tmp));
    out << value.dump(2) << '\n';
  }
  fs::rename(tmp, path);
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
  auto all = list_checkpoints((fs::path(run_dir) / "checkpoints").string());
  if (all.empty())
    throw CheckpointError(fmt::format("run directory \"{}\" has no checkpoint.", run_dir));
  return all.back().path;
}

}  // namespace utopia::runner
