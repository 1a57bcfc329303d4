// Helpers for tests that train: small experiments in fresh temporary run directories.
#pragma once

#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>

#include <nlohmann/json.hpp>

#include "utopia/runner/experiment.h"

namespace utopia::test {

// A text file's whole contents ("" when it cannot be read).
inline std::string read_text(const std::string& path) {
  std::ifstream in(path);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

inline std::string fresh_dir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() / ("utopia_test_" + name);
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir.string();
}

// QMIX on mmdp at a budget of a few seconds.
inline nlohmann::json small_qmix_config(int64_t env_steps, int num_envs) {
  return {
      {"env", {{"name", "mmdp"}, {"wrappers", {{{"name", "distractors"}, {"k", 2}}}}}},
      {"algo",
       {{"name", "qmix"},
        {"batch_size", 8},
        {"epsilon_anneal_steps", 1000},
        {"target_update_interval", 10},
        {"td_lambda", 0.5},
        {"rnn_hidden", 16}}},
      {"train", {{"env_steps", env_steps}, {"num_envs", num_envs}, {"seed", 11}}},
      {"eval", {{"interval", 200}, {"episodes", 3}}},
      {"checkpoint", {{"interval", 700}, {"keep", 2}}},
      {"log", {{"interval", 100}, {"progress", "off"}}},
  };
}

}  // namespace utopia::test
