// `utopia bench`: runs a suite's cells as child processes of utopia itself, N at a
// time, one LibTorch thread each. A finished cell is never rerun; an unfinished one
// resumes from its checkpoint; a failed one is recorded (exit code and first error
// line) while the others go on; SIGINT/SIGTERM is passed to every running cell, each
// saves its checkpoint, and the same command later resumes the suite.
#pragma once

#include <string>
#include <vector>

#include "utopia/bench/report.h"

namespace utopia::bench {

struct BenchOptions {
  std::string suite;              // the suite file
  std::vector<std::string> sets;  // --set overrides of the suite file
  std::string preset = "full";
  int jobs = 0;                 // 0: the number of cores
  std::string out;              // "" = bench/<suite name>-<preset>
  std::string utopia;           // this binary, started for each cell
  bool plain_progress = false;  // plain lines (CI=true, not a terminal)
  bool quiet = false;           // no progress at all
};

struct BenchResult {
  std::string dir;
  int done = 0, failed = 0, left = 0;  // left: not run because the suite was stopped
  bool stopped = false;
  ReportResult report;  // written when the suite ran to its end
};

// Throws ConfigError for a bad suite file, UserError for a suite directory holding a
// different suite (other than added cells or raised budgets).
BenchResult run_bench(const BenchOptions& options);

}  // namespace utopia::bench
