// Metrics files: fixed columns, nulls for missing values, truncation on resume.
#include <cmath>
#include <filesystem>
#include <fstream>

#include <catch2/catch.hpp>

#include "utopia/core/metrics.h"

using namespace utopia;
namespace fs = std::filesystem;

TEST_CASE("metrics rows go to JSONL and CSV, and a resumed writer drops later rows",
          "[core][metrics]") {
  fs::path dir = fs::temp_directory_path() / "utopia_test_metrics";
  fs::remove_all(dir);
  fs::create_directories(dir);
  {
    MetricsWriter w(dir.string(), {"env_steps", "losses/td_error"});
    w.write({{"env_steps", 10}, {"losses/td_error", 0.5}});
    w.write({{"env_steps", 20}});
    w.write({{"env_steps", 30}, {"losses/td_error", std::nan("")}});
  }
  auto rows = read_metrics_jsonl((dir / "metrics.jsonl").string());
  REQUIRE(rows.size() == 3);
  REQUIRE(rows[0].at("losses/td_error") == 0.5);
  REQUIRE(std::isnan(rows[1].at("losses/td_error")));
  {
    std::ifstream csv(dir / "metrics.csv");
    std::string header, first;
    std::getline(csv, header);
    std::getline(csv, first);
    REQUIRE(header == "env_steps,losses/td_error");
    REQUIRE(first == "10,0.5");
  }
  {
    MetricsWriter resumed(dir.string(), {"env_steps", "losses/td_error"}, /*keep_rows=*/1);
    REQUIRE(resumed.rows_written() == 1);
    resumed.write({{"env_steps", 40}});
  }
  rows = read_metrics_jsonl((dir / "metrics.jsonl").string());
  REQUIRE(rows.size() == 2);
  REQUIRE(rows[1].at("env_steps") == 40);
  std::ifstream csv(dir / "metrics.csv");
  int lines = 0;
  for (std::string line; std::getline(csv, line);) ++lines;
  REQUIRE(lines == 3);
  fs::remove_all(dir);
}

TEST_CASE("a metrics key that is not a column is refused, not dropped", "[core][metrics]") {
  fs::path dir = fs::temp_directory_path() / "utopia_test_metrics_unknown";
  fs::remove_all(dir);
  fs::create_directories(dir);
  MetricsWriter w(dir.string(), {"env_steps", "losses/td_error"});
  REQUIRE_THROWS_WITH(w.write({{"env_steps", 10}, {"losses/td_eror", 0.5}}),
                      Catch::Contains("\"losses/td_eror\"") && Catch::Contains("not one of"));
  REQUIRE(w.rows_written() == 0);
}

TEST_CASE("a run resumed by a build with other columns keeps every CSV cell under its name",
          "[core][metrics]") {
  fs::path dir = fs::temp_directory_path() / "utopia_test_metrics_columns";
  fs::remove_all(dir);
  fs::create_directories(dir);
  {
    MetricsWriter w(dir.string(), {"env_steps", "old/metric", "eval/return_mean"});
    w.write({{"env_steps", 10}, {"old/metric", 1.5}, {"eval/return_mean", 2}});
    w.write({{"env_steps", 20}, {"old/metric", 2.5}});
  }
  {
    // The new build adds eval/length_mean and no longer logs old/metric.
    MetricsWriter resumed(dir.string(), {"env_steps", "eval/return_mean", "eval/length_mean"},
                          /*keep_rows=*/2);
    resumed.write({{"env_steps", 30}, {"eval/return_mean", 4}, {"eval/length_mean", 7}});
  }
  std::ifstream csv(dir / "metrics.csv");
  std::vector<std::string> lines;
  for (std::string line; std::getline(csv, line);) lines.push_back(line);
  REQUIRE(lines ==
          std::vector<std::string>{"env_steps,eval/return_mean,eval/length_mean,old/metric",
                                   "10,2,,1.5", "20,,,2.5", "30,4,7,"});
  auto rows = read_metrics_jsonl((dir / "metrics.jsonl").string());
  REQUIRE(rows.size() == 3);
  REQUIRE(rows[0].at("old/metric") == 1.5);
  REQUIRE(rows[2].at("eval/length_mean") == 7);
  REQUIRE(rows[2].count("old/metric") == 0);
  fs::remove_all(dir);
}
