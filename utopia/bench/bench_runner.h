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

// Where the cells run: here, N at a time, or as the tasks of a Slurm job array
// (sbatch; one cell a task, each with the local rules for finished and resumed cells).
enum class Launcher { local, slurm };

struct BenchOptions {
  std::string suite;              // the suite file
  std::vector<std::string> sets;  // --set overrides of the suite file
  std::string preset = "full";
  int jobs = 0;                 // 0: the number of cores
  std::string out;              // "" = bench/<suite name>-<preset>
  std::string utopia;           // this binary, started for each cell
  bool plain_progress = false;  // plain lines (CI=true, not a terminal)
  bool quiet = false;           // no progress at all
  Launcher launcher = Launcher::local;
  std::vector<std::string>
      slurm_args;  // passed to sbatch as they are (--partition=..., --time=...)
  // Runs only the cell of this index (0-based, as --list orders them) in the foreground,
  // without the suite's lock: what each task of a Slurm array runs. -1: every cell.
  int cell = -1;
};

struct BenchResult {
  std::string dir;
  int done = 0, failed = 0, left = 0;  // left: not run because the suite was stopped
  bool stopped = false;
  ReportResult report;  // written when the suite ran to its end
  // --launcher slurm: the job array submitted (empty when every cell was done).
  std::string slurm_job;
  int submitted = 0;
  // --cell: how that cell's run ended (its exit code).
  int cell_exit_code = 0;
};

// Throws ConfigError for a bad suite file, UserError for a suite directory holding a
// different suite (other than added cells or raised budgets), std::runtime_error when
// sbatch refuses the job.
BenchResult run_bench(const BenchOptions& options);

}  // namespace utopia::bench
