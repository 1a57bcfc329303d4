// The checkpoint frame: atomic writes, checksums, truncation and corruption refused.
#include <filesystem>
#include <fstream>

#include <catch2/catch.hpp>

#include "utopia/core/checkpoint_file.h"
#include "utopia/core/errors.h"

using namespace utopia;
namespace fs = std::filesystem;

TEST_CASE("checkpoint files round-trip and refuse damage", "[core][checkpoint]") {
  fs::path dir = fs::temp_directory_path() / "utopia_test_ckpt_file";
  fs::remove_all(dir);
  std::string payload(100000, '\0');
  for (size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<char>(i * 31 % 251);
  std::string path = checkpoint_path(dir.string(), 1234);
  write_checkpoint_file(path, payload);
  REQUIRE(read_checkpoint_file(path) == payload);
  REQUIRE_FALSE(fs::exists(path + ".tmp"));

  // Truncated.
  fs::copy_file(path, dir / "trunc.utck");
  fs::resize_file(dir / "trunc.utck", fs::file_size(path) - 10);
  REQUIRE_THROWS_AS(read_checkpoint_file((dir / "trunc.utck").string()), CheckpointError);
  REQUIRE_THROWS_WITH(read_checkpoint_file((dir / "trunc.utck").string()),
                      Catch::Contains("trunc.utck") && Catch::Contains("truncated"));
  // One flipped byte.
  fs::copy_file(path, dir / "flip.utck");
  {
    std::fstream f(dir / "flip.utck", std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(5000);
    f.put('x');
  }
  REQUIRE_THROWS_WITH(read_checkpoint_file((dir / "flip.utck").string()),
                      Catch::Contains("corrupted"));
  // Not a checkpoint at all.
  std::ofstream(dir / "junk.utck") << "hello";
  REQUIRE_THROWS_WITH(read_checkpoint_file((dir / "junk.utck").string()),
                      Catch::Contains("not a utopia checkpoint"));
  REQUIRE_THROWS_AS(read_checkpoint_file((dir / "absent.utck").string()), CheckpointError);
  fs::remove_all(dir);
}

TEST_CASE("checkpoints are listed by step and pruned to the newest K", "[core][checkpoint]") {
  fs::path dir = fs::temp_directory_path() / "utopia_test_ckpt_prune";
  fs::remove_all(dir);
  for (int64_t step : {300, 100, 200, 1000})
    write_checkpoint_file(checkpoint_path(dir.string(), step), "x");
  auto all = list_checkpoints(dir.string());
  REQUIRE(all.size() == 4);
  REQUIRE(all.front().env_steps == 100);
  REQUIRE(all.back().env_steps == 1000);
  prune_checkpoints(dir.string(), 2);
  all = list_checkpoints(dir.string());
  REQUIRE(all.size() == 2);
  REQUIRE(all[0].env_steps == 300);
  REQUIRE(all[1].env_steps == 1000);
  fs::remove_all(dir);
}

TEST_CASE("pruning keeps the earliest checkpoint at or past each milestone, with its shards",
          "[core][checkpoint]") {
  fs::path dir = fs::temp_directory_path() / "utopia_test_ckpt_milestones";
  fs::remove_all(dir);
  for (int64_t step : {100, 200, 300, 1000, 1100, 1200}) {
    const std::string path = checkpoint_path(dir.string(), step);
    write_checkpoint_file(checkpoint_shard_path(path, 1), "shard");
    write_checkpoint_file(path, "x");
  }
  // Newest 2: 1100, 1200. Milestone 150 keeps 200, 1000 keeps 1000 itself, 5000 none yet.
  prune_checkpoints(dir.string(), 2, {150, 1000, 5000});
  std::vector<int64_t> steps;
  for (const auto& c : list_checkpoints(dir.string())) steps.push_back(c.env_steps);
  REQUIRE(steps == std::vector<int64_t>{200, 1000, 1100, 1200});
  for (int64_t step : {100, 200, 300, 1000, 1100, 1200}) {
    const bool kept = step != 100 && step != 300;
    CAPTURE(step);
    REQUIRE(fs::exists(checkpoint_shard_path(checkpoint_path(dir.string(), step), 1)) == kept);
  }
  fs::remove_all(dir);
}
