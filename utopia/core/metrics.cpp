#include "utopia/core/metrics.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <stdexcept>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

namespace utopia {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

std::vector<std::string> read_lines(const fs::path& path) {
  std::vector<std::string> lines;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) lines.push_back(line);
  return lines;
}

void keep_first_lines(const fs::path& path, size_t n) {
  if (!fs::exists(path)) return;
  auto lines = read_lines(path);
  if (lines.size() <= n) return;
  std::string kept;
  for (size_t i = 0; i < n; ++i) kept += lines[i] + '\n';
  write_file_atomically(path.string(), kept);
}

// "a,,b" -> {"a", "", "b"}: empty cells kept, the last one included.
std::vector<std::string> split_cells(const std::string& line) {
  std::vector<std::string> cells(1);
  for (char c : line) {
    if (c == ',')
      cells.emplace_back();
    else
      cells.back() += c;
  }
  return cells;
}

std::string join_cells(const std::vector<std::string>& cells) {
  std::string out;
  for (size_t i = 0; i < cells.size(); ++i) out += (i ? "," : "") + cells[i];
  return out;
}

// The CSV's columns for this writer: the current columns, then any the file's rows have
// and this build no longer writes (kept, empty from now on). Writes the header of a new
// file; when the file's header differs (a run resumed by a build that logs another
// metric), rewrites the file under the new one, each old cell moved to its column by name.
std::vector<std::string> prepare_csv(const fs::path& path,
                                     const std::vector<std::string>& columns) {
  const auto lines = fs::exists(path) ? read_lines(path) : std::vector<std::string>{};
  if (lines.size() <= 1) {  // no rows to keep
    if (lines.empty() || lines[0] != join_cells(columns))
      write_file_atomically(path.string(), join_cells(columns) + '\n');
    return columns;
  }
  const std::vector<std::string> old_columns = split_cells(lines[0]);
  std::vector<std::string> merged = columns;
  for (const auto& c : old_columns)
    if (std::find(merged.begin(), merged.end(), c) == merged.end()) merged.push_back(c);
  if (merged == old_columns) return merged;
  std::vector<size_t> where(old_columns.size());
  for (size_t i = 0; i < old_columns.size(); ++i)
    where[i] = static_cast<size_t>(std::find(merged.begin(), merged.end(), old_columns[i]) -
                                   merged.begin());
  std::string text = join_cells(merged) + '\n';
  for (size_t r = 1; r < lines.size(); ++r) {
    const std::vector<std::string> cells = split_cells(lines[r]);
    if (cells.size() != old_columns.size())
      throw std::runtime_error(fmt::format("{}: row {} has {} cells under a header of {}",
                                           path.string(), r, cells.size(), old_columns.size()));
    std::vector<std::string> moved(merged.size());
    for (size_t i = 0; i < cells.size(); ++i) moved[where[i]] = cells[i];
    text += join_cells(moved) + '\n';
  }
  write_file_atomically(path.string(), text);
  return merged;
}

}  // namespace

MetricsWriter::MetricsWriter(const std::string& dir, std::vector<std::string> columns,
                             int64_t keep_rows)
    : columns_(std::move(columns)) {
  fs::path jsonl_path = fs::path(dir) / "metrics.jsonl";
  fs::path csv_path = fs::path(dir) / "metrics.csv";
  if (keep_rows >= 0) {
    keep_first_lines(jsonl_path, static_cast<size_t>(keep_rows));
    keep_first_lines(csv_path, static_cast<size_t>(keep_rows) + 1);  // + header
  }
  csv_columns_ = prepare_csv(csv_path, columns_);
  rows_ = static_cast<int64_t>(fs::exists(jsonl_path) ? read_lines(jsonl_path).size() : 0);
  jsonl_ = std::make_unique<AppendFile>(jsonl_path.string());
  csv_ = std::make_unique<AppendFile>(csv_path.string());
}

void MetricsWriter::write(const MetricRow& row) {
  // A key outside the columns is a name an algorithm forgot to list in metric_names():
  // refused, not dropped, so no scalar is silently lost.
  for (const auto& [name, value] : row)
    if (std::find(columns_.begin(), columns_.end(), name) == columns_.end())
      throw std::logic_error(fmt::format(
          "metrics row has \"{}\", which is not one of the run's metric columns", name));
  json line = json::object();
  for (const auto& c : columns_) {
    auto it = row.find(c);
    line[c] = it != row.end() && std::isfinite(it->second) ? json(it->second) : json(nullptr);
  }
  std::string csv_line;
  for (size_t i = 0; i < csv_columns_.size(); ++i) {
    auto it = row.find(csv_columns_[i]);
    if (i) csv_line += ',';
    if (it != row.end() && std::isfinite(it->second)) csv_line += fmt::format("{}", it->second);
  }
  jsonl_->write(line.dump() + '\n');
  csv_->write(csv_line + '\n');
  ++rows_;
}

std::vector<MetricRow> read_metrics_jsonl(const std::string& path) {
  std::vector<MetricRow> rows;
  for (const auto& line : read_lines(path)) {
    MetricRow row;
    json j = json::parse(line);
    for (auto it = j.begin(); it != j.end(); ++it)
      row[it.key()] = it->is_number() ? it->get<double>() : std::nan("");
    rows.push_back(std::move(row));
  }
  return rows;
}

}  // namespace utopia
