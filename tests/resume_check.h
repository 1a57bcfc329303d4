// Exact-resume check shared by the algorithm tests: train a run to its budget; train
// the same experiment stopped at `stop_at` env steps and resumed to the budget; compare
// the metrics rows (without the timing columns) and the final parameters.
#pragma once

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "run_test_util.h"
#include "utopia/core/checkpoint_file.h"
#include "utopia/core/metrics.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/trainer.h"

namespace utopia::test {

// A run's metrics rows without the columns that measure time.
inline std::vector<MetricRow> timeless_rows(const std::string& run_dir) {
  auto rows = read_metrics_jsonl((std::filesystem::path(run_dir) / "metrics.jsonl").string());
  for (auto& row : rows)
    for (auto it = row.begin(); it != row.end();)
      it = (it->first == "wall_seconds" || it->first == "charts/SPS" ||
            it->first.rfind("time/", 0) == 0)
               ? row.erase(it)
               : std::next(it);
  return rows;
}

// The parameters of a run directory's latest checkpoint.
inline std::vector<float> final_parameters(const runner::Experiment& x,
                                           const std::string& run_dir) {
  auto algorithm = x.make_algorithm(x.make_env()->spec(), 0);
  runner::load_algorithm(
      list_checkpoints((std::filesystem::path(run_dir) / "checkpoints").string()).back().path,
      x.config, *algorithm);
  return algorithm->parameter_snapshot();
}

struct ResumeComparison {
  bool full_finished = false, stopped_early = false, resumed_finished = false;
  bool stopped_mid_batch = false;                  // the stop came between a batch's updates
  std::vector<MetricRow> full_rows, resumed_rows;  // timing columns removed
  std::vector<float> full_parameters, resumed_parameters;
};

inline ResumeComparison compare_resume(const runner::Experiment& x, const std::string& name,
                                       int64_t stop_at) {
  namespace fs = std::filesystem;
  ResumeComparison c;
  const std::string full = fresh_dir(name + "_full"), parts = fresh_dir(name + "_parts");
  runner::TrainerOptions quiet;
  quiet.quiet = true;
  c.full_finished = runner::train(x, full, quiet).finished;
  auto stop = quiet;
  stop.stop_when = [stop_at](int64_t steps) { return steps >= stop_at; };
  c.stopped_early = !runner::train(x, parts, stop).finished;
  c.stopped_mid_batch =
      read_text((fs::path(parts) / "log.txt").string())
          .find("stopped in the middle of the last batch's updates") != std::string::npos;
  auto resume = quiet;
  resume.resume = true;
  c.resumed_finished = runner::train(x, parts, resume).finished;
  c.full_rows = timeless_rows(full);
  c.resumed_rows = timeless_rows(parts);
  c.full_parameters = final_parameters(x, full);
  c.resumed_parameters = final_parameters(x, parts);
  return c;
}

// Same keys and values (NaN equal to NaN) in every row.
inline bool same_rows(const std::vector<MetricRow>& a, const std::vector<MetricRow>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (a[i].size() != b[i].size()) return false;
    for (const auto& [key, value] : a[i]) {
      auto it = b[i].find(key);
      if (it == b[i].end()) return false;
      if (!(value == it->second || (std::isnan(value) && std::isnan(it->second)))) return false;
    }
  }
  return true;
}

}  // namespace utopia::test
