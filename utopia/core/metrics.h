// Metrics sinks: one row per log point, written to metrics.jsonl and metrics.csv with
// a fixed set of columns (CleanRL-style names). A value that is absent or NaN is
// written as null (JSONL) or an empty cell (CSV).
#pragma once

#include <cstdint>
#include <fstream>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "utopia/core/file_io.h"

namespace utopia {

using MetricRow = std::map<std::string, double>;

class MetricsWriter {
 public:
  // Opens (creating or appending to) dir/metrics.jsonl and dir/metrics.csv. When
  // `keep_rows` >= 0, existing files are first cut to their first `keep_rows` rows:
  // a resumed run drops what was logged after its checkpoint. A CSV whose header differs
  // from `columns` (a run resumed by a build that logs other metrics) is rewritten under
  // both: the current columns, then the file's others, each cell kept under its name.
  MetricsWriter(const std::string& dir, std::vector<std::string> columns, int64_t keep_rows = 0);

  // Throws std::logic_error for a key that is not a column (a programming error).
  void write(const MetricRow& row);
  int64_t rows_written() const { return rows_; }

 private:
  std::vector<std::string> columns_;      // what a row may hold (JSONL keys)
  std::vector<std::string> csv_columns_;  // columns_, then any older ones the CSV keeps
  std::unique_ptr<AppendFile> jsonl_, csv_;
  int64_t rows_ = 0;
};

// Reads metrics.jsonl back (for tests, summaries and bench tables).
std::vector<MetricRow> read_metrics_jsonl(const std::string& path);

}  // namespace utopia
