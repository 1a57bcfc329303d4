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

}  // namespace

MetricsWriter::MetricsWriter(const std::string& dir, std::vector<std::string> columns,
                             int64_t keep_rows)
    : columns_(std::move(columns)) {
  fs::path jsonl_path = fs::path(dir) / "metrics.jsonl";
  fs::path csv_path = fs::path(dir) / "metrics.csv";
  keep_first_lines(jsonl_path, static_cast<size_t>(keep_rows));
  keep_first_lines(csv_path, static_cast<size_t>(keep_rows) + 1);  // + header
  bool csv_has_header = fs::exists(csv_path) && fs::file_size(csv_path) > 0;
  rows_ = static_cast<int64_t>(fs::exists(jsonl_path) ? read_lines(jsonl_path).size() : 0);
  jsonl_ = std::make_unique<AppendFile>(jsonl_path.string());
  csv_ = std::make_unique<AppendFile>(csv_path.string());
  if (!csv_has_header) {
    std::string header;
    for (size_t i = 0; i < columns_.size(); ++i) header += (i ? "," : "") + columns_[i];
    csv_->write(header + '\n');
  }
}

void MetricsWriter::write(const MetricRow& row) {
  // A key outside the columns is a name an algorithm forgot to list in metric_names():
  // refused, not dropped, so no scalar is silently lost.
  for (const auto& [name, value] : row)
    if (std::find(columns_.begin(), columns_.end(), name) == columns_.end())
      throw std::logic_error(fmt::format(
          "metrics row has \"{}\", which is not one of the run's metric columns", name));
  json line = json::object();
  std::string csv_line;
  for (size_t i = 0; i < columns_.size(); ++i) {
    auto it = row.find(columns_[i]);
    bool present = it != row.end() && std::isfinite(it->second);
    line[columns_[i]] = present ? json(it->second) : json(nullptr);
    if (i) csv_line += ',';
    if (present) csv_line += fmt::format("{}", it->second);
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
