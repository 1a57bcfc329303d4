#include "utopia/bench/report.h"

#include <spawn.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <set>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include "utopia/bench/stats.h"
#include "utopia/core/errors.h"
#include "utopia/core/file_io.h"
#include "utopia/runner/run_dir.h"

#ifndef UTOPIA_PYTHON_DIR
#define UTOPIA_PYTHON_DIR ""
#endif

extern char** environ;

namespace utopia::bench {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

constexpr uint64_t kBootstrapSeed = 20211206;  // fixed: the same report every time

struct CellData {
  json record;  // from suite.json
  std::vector<std::pair<int64_t, double>> curve, threshold_curve;
  double wall_seconds = NAN, sps = NAN;
  bool finished = false, present = false;
};

std::optional<double> number(const json& row, const std::string& key) {
  auto it = row.find(key);
  if (it == row.end() || !it->is_number()) return std::nullopt;
  return it->get<double>();
}

CellData read_cell(const fs::path& dir, const json& record, const std::string& metric,
                   const std::string& threshold_metric) {
  CellData d;
  d.record = record;
  const fs::path run = dir / record.at("dir").get<std::string>();
  std::ifstream in(run / "metrics.jsonl");
  if (!in) return d;
  d.present = true;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    json row;
    try {
      row = json::parse(line);
    } catch (const json::exception&) {
      continue;  // a row cut by a kill: the run rewrites it on resume
    }
    const int64_t steps = row.value("env_steps", int64_t{0});
    if (auto v = number(row, metric)) d.curve.emplace_back(steps, *v);
    if (auto v = number(row, threshold_metric)) d.threshold_curve.emplace_back(steps, *v);
  }
  try {
    json summary = runner::read_json_file((run / "summary.json").string());
    d.wall_seconds = summary.value("wall_seconds", NAN);
    d.sps = summary.value("sps", NAN);
    d.finished = summary.value("finished", false);
  } catch (const std::exception&) {
  }
  return d;
}

// The evaluation at `budget`: the first at or after it (evaluations fall on batch
// boundaries, a few steps past their due point); 0: the last one.
std::optional<std::pair<int64_t, double>> at_budget(
    const std::vector<std::pair<int64_t, double>>& curve, int64_t budget) {
  if (curve.empty()) return std::nullopt;
  if (budget == 0) return curve.back();
  for (const auto& point : curve)
    if (point.first >= budget) return point;
  return std::nullopt;  // the run has not reached the budget
}

std::string group_of(const json& record) {
  std::string out;
  for (const json& axis : record.at("axes"))
    out += (out.empty() ? "" : " ") + axis[0].get<std::string>() + "=" + axis[1].get<std::string>();
  return out.empty() ? "-" : out;
}

std::string csv_field(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

std::string num(double v, const char* format = "{:.4g}") {
  return std::isfinite(v) ? fmt::format(fmt::runtime(format), v) : "";
}

std::string budget_name(int64_t b) { return b == 0 ? "final" : std::to_string(b); }

// The env steps of the seeds that reached the threshold.
std::vector<double> reached_steps(const std::vector<std::optional<int64_t>>& per_seed) {
  std::vector<double> steps;
  for (const auto& s : per_seed)
    if (s) steps.push_back(static_cast<double>(*s));
  return steps;
}

// The worst of the seeds' values (the lowest when higher is better), with its seed.
std::optional<std::pair<double, uint64_t>> worst_of(
    const std::vector<std::pair<double, uint64_t>>& values, bool higher_is_better) {
  std::optional<std::pair<double, uint64_t>> worst;
  for (const auto& v : values)
    if (!worst || (higher_is_better ? v.first < worst->first : v.first > worst->first)) worst = v;
  return worst;
}

// "| label | g1 | g2 |\n|---|---|---|\n" (and `extra` more columns).
std::string table_header(const std::vector<std::string>& groups, const std::string& extra = "") {
  std::string md = "| label |";
  for (const auto& g : groups) md += " " + g + " |";
  if (!extra.empty()) md += " " + extra + " |";
  md += "\n|---|";
  for (size_t i = 0; i < groups.size() + (extra.empty() ? 0 : 1); ++i) md += "---|";
  return md + "\n";
}

}  // namespace

std::string plotting_python() {
  if (const char* p = std::getenv("UTOPIA_PYTHON"); p != nullptr && *p != '\0') return p;
  if (fs::exists("/usr/bin/python3")) return "/usr/bin/python3";
  return "python3";
}

std::string plot_script() { return (fs::path(UTOPIA_PYTHON_DIR) / "utopia_plot.py").string(); }

std::string run_plot_script(const std::vector<std::string>& args) {
  std::vector<std::string> storage = {plotting_python(), plot_script()};
  storage.insert(storage.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : storage) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  int error = posix_spawnp(&pid, argv[0], nullptr, nullptr, argv.data(), environ);
  if (error != 0) return fmt::format("cannot start {}: {}", storage[0], std::strerror(error));
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return "";
  return fmt::format("{} {} failed (status {}); its message is above", storage[0], storage[1],
                     WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status));
}

ReportResult write_report(const std::string& suite_dir) {
  const fs::path dir = suite_dir;
  if (!fs::exists(dir / "suite.json"))
    throw UserError(
        fmt::format("\"{}\" is not a suite directory: it has no suite.json.", suite_dir));
  const json suite = runner::read_json_file((dir / "suite.json").string());
  const json& report = suite.at("report");
  const std::string metric = report.at("metric").get<std::string>();
  const bool higher = report.at("higher_is_better").get<bool>();
  std::string threshold_metric = report.at("threshold_metric").get<std::string>();
  if (threshold_metric.empty()) threshold_metric = metric;
  // A plain double and a flag, not std::optional: GCC 12 warns falsely on the latter here.
  const bool threshold = !report.at("threshold").is_null();
  const double threshold_value = threshold ? report.at("threshold").get<double>() : 0.0;
  std::vector<int64_t> budgets = report.at("budgets").get<std::vector<int64_t>>();
  if (budgets.empty()) budgets = {0};
  const int resamples = report.at("bootstrap_resamples").get<int>();

  std::vector<CellData> cells;
  for (const json& record : suite.at("cells"))
    cells.push_back(read_cell(dir, record, metric, threshold_metric));

  // results.csv: one row per cell and budget.
  std::string csv =
      "cell,label,group,seed,budget,env_steps,value,steps_to_threshold,worst_after_threshold,"
      "wall_seconds,sps,finished,dir\n";
  // Scores per (label, budget) -> group -> seeds' values, in the suite's order.
  std::vector<std::string> labels, groups;
  std::map<std::string, std::map<std::string, std::map<int64_t, std::vector<double>>>> scores;
  std::map<std::string, std::map<std::string, std::vector<std::optional<int64_t>>>> reached;
  std::map<std::string, std::map<std::string, std::vector<double>>> walls, rates;
  // The worst evaluation after the threshold, per (label, group, budget): (value, seed).
  using SeedValues = std::vector<std::pair<double, uint64_t>>;
  std::map<std::string, std::map<std::string, std::map<int64_t, SeedValues>>> worst_after;
  std::map<std::string, std::map<std::string, SeedValues>> worst_after_all;
  for (const CellData& c : cells) {
    const std::string label = c.record.at("label").get<std::string>();
    const std::string group = group_of(c.record);
    if (std::find(labels.begin(), labels.end(), label) == labels.end()) labels.push_back(label);
    if (std::find(groups.begin(), groups.end(), group) == groups.end()) groups.push_back(group);
    if (!c.present) continue;
    std::optional<int64_t> to_threshold;
    if (threshold) to_threshold = steps_to_threshold(c.threshold_curve, threshold_value, higher);
    // A cell still running counts where its figure is final: a threshold it has reached,
    // a budget it has passed. It has not failed to reach the threshold yet, and its wall
    // time and last evaluation are not those of a whole run.
    if (c.finished || to_threshold) reached[label][group].push_back(to_threshold);
    const uint64_t seed = c.record.at("seed").get<uint64_t>();
    if (threshold && c.finished)
      if (auto w = worst_after_threshold(c.threshold_curve, threshold_value, higher))
        worst_after_all[label][group].emplace_back(*w, seed);
    if (c.finished) {
      walls[label][group].push_back(c.wall_seconds);
      rates[label][group].push_back(c.sps);
    }
    for (int64_t b : budgets) {
      auto point = b == 0 && !c.finished ? std::nullopt : at_budget(c.curve, b);
      if (point) scores[label][group][b].push_back(point->second);
      // Up to the evaluation that stands for the budget (the whole curve for "final").
      std::optional<double> worst;
      if (threshold && point)
        worst = worst_after_threshold(c.threshold_curve, threshold_value, higher,
                                      b == 0 ? 0 : point->first);
      if (worst) worst_after[label][group][b].emplace_back(*worst, seed);
      csv += fmt::format(
          "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
          csv_field(c.record.at("id").get<std::string>()), csv_field(label), csv_field(group), seed,
          budget_name(b), point ? std::to_string(point->first) : "",
          point ? num(point->second, "{:.6g}") : "",
          to_threshold ? std::to_string(*to_threshold) : "", worst ? num(*worst, "{:.6g}") : "",
          num(c.wall_seconds, "{:.1f}"), num(c.sps, "{:.1f}"), c.finished ? "true" : "false",
          csv_field(c.record.at("dir").get<std::string>()));
    }
  }

  // summary.csv and results.md.
  std::string summary =
      "label,group,budget,n,mean,std,iqm,iqm_ci_low,iqm_ci_high,reached,"
      "median_steps_to_threshold,worst_after_threshold,mean_wall_seconds,mean_sps\n";
  std::string md = fmt::format(
      "# {}\n\n{}\n\nPreset `{}`; metric `{}` ({} is better); IQM with "
      "a 95% stratified-bootstrap interval ({} resamples), mean ± "
      "standard deviation over seeds, and n seeds.\n",
      fs::path(suite.at("suite").get<std::string>()).filename().string(),
      suite.value("description", ""), suite.at("preset").get<std::string>(), metric,
      higher ? "higher" : "lower", resamples);
  const bool aggregate = groups.size() > 1;
  for (int64_t b : budgets) {
    md += fmt::format("\n## {} at {}\n\n", metric,
                      b == 0 ? "the end of each run" : fmt::format("{} env steps", b));
    md += table_header(groups, aggregate ? "all (stratified)" : "");
    for (const auto& label : labels) {
      md += "| " + label + " |";
      std::vector<std::vector<double>> tasks;
      for (const auto& g : groups) {
        const std::vector<double>& x = scores[label][g][b];
        if (x.empty()) {
          md += " n/a |";
          continue;
        }
        tasks.push_back(x);
        const Interval ci = bootstrap_iqm_interval({x}, resamples, kBootstrapSeed);
        const double iqm = interquartile_mean(x);
        md += fmt::format(" {} [{}, {}]; {} ± {} ({}) |", num(iqm), num(ci.low), num(ci.high),
                          num(mean(x)), num(standard_deviation(x)), x.size());
        const auto& r = reached[label][g];
        const std::vector<double> steps = reached_steps(r);
        const std::optional<std::pair<double, uint64_t>> worst =
            worst_of(worst_after[label][g][b], higher);
        summary += fmt::format(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n", csv_field(label), csv_field(g),
            budget_name(b), x.size(), num(mean(x), "{:.6g}"), num(standard_deviation(x), "{:.6g}"),
            num(iqm, "{:.6g}"), num(ci.low, "{:.6g}"), num(ci.high, "{:.6g}"),
            threshold ? fmt::format("{}/{}", steps.size(), r.size()) : "",
            steps.empty() ? "" : num(percentile(steps, 50), "{:.0f}"),
            worst ? num(worst->first, "{:.6g}") : "", num(mean(walls[label][g]), "{:.1f}"),
            num(mean(rates[label][g]), "{:.1f}"));
      }
      if (aggregate) {
        if (tasks.size() == groups.size()) {
          std::vector<double> pooled;
          for (const auto& t : tasks) pooled.insert(pooled.end(), t.begin(), t.end());
          const Interval ci = bootstrap_iqm_interval(tasks, resamples, kBootstrapSeed);
          md += fmt::format(" {} [{}, {}] |", num(interquartile_mean(pooled)), num(ci.low),
                            num(ci.high));
        } else {
          md += " n/a |";
        }
      }
      md += "\n";
    }
  }
  if (threshold) {
    md += fmt::format(
        "\n## env steps to {} {} {}\n\nSeeds that reached it, the median of "
        "their first evaluation at it, and the worst evaluation after it over those seeds "
        "(with its seed).\n\n",
        threshold_metric, higher ? ">=" : "<=", threshold_value);
    md += table_header(groups);
    for (const auto& label : labels) {
      md += "| " + label + " |";
      for (const auto& g : groups) {
        const auto& r = reached[label][g];
        const std::vector<double> steps = reached_steps(r);
        const auto worst = worst_of(worst_after_all[label][g], higher);
        md += r.empty()
                  ? " n/a |"
                  : fmt::format(
                        " {}/{}{}{} |", steps.size(), r.size(),
                        steps.empty() ? "" : ", median " + num(percentile(steps, 50), "{:.0f}"),
                        worst ? fmt::format("; worst after it {} (seed {})", num(worst->first),
                                            worst->second)
                              : "");
      }
      md += "\n";
    }
  }
  md += "\n## wall time per run and SPS (mean over seeds)\n\n" + table_header(groups);
  for (const auto& label : labels) {
    md += "| " + label + " |";
    for (const auto& g : groups) {
      const auto& w = walls[label][g];
      md += w.empty() ? " n/a |"
                      : fmt::format(" {} s, {} SPS |", num(mean(w), "{:.0f}"),
                                    num(mean(rates[label][g]), "{:.0f}"));
    }
    md += "\n";
  }
  int missing = 0;
  for (const CellData& c : cells) missing += !c.present || !c.finished;
  if (missing > 0)
    md += fmt::format(
        "\n{} of {} cells have not finished. The tables hold what is final: a value at a budget "
        "a cell has passed, a threshold it has reached; the end of a run, a threshold not "
        "reached, the worst evaluation after it and wall times count finished cells only.\n",
        missing, cells.size());

  ReportResult result;
  for (const auto& [name, contents] : std::vector<std::pair<std::string, std::string>>{
           {"results.csv", csv}, {"summary.csv", summary}, {"results.md", md}}) {
    write_file_atomically((dir / name).string(), contents);
    result.written.push_back((dir / name).string());
  }
  result.plot_problem = run_plot_script({"suite", dir.string(), "--metric", metric});
  if (result.plot_problem.empty()) result.written.push_back((dir / "index.html").string());
  return result;
}

}  // namespace utopia::bench
