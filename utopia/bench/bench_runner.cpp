#include "utopia/bench/bench_runner.h"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <thread>

#include <fmt/format.h>
#include <fmt/ranges.h>
#include <nlohmann/json.hpp>

#include "utopia/bench/report.h"
#include "utopia/bench/suite.h"
#include "utopia/core/errors.h"
#include "utopia/core/file_io.h"
#include "utopia/core/progress.h"
#include "utopia/core/stop_signal.h"
#include "utopia/runner/checkpoint.h"
#include "utopia/runner/run_dir.h"

extern char** environ;

namespace utopia::bench {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

enum class CellState { kPending, kRunning, kDone, kFailed };

struct CellRun {
  const Cell* cell = nullptr;
  CellState state = CellState::kPending;
  pid_t pid = -1;
  int exit_code = 0;
  std::string error;
  bool resume = false;
  int64_t steps = 0;  // env steps so far (from its metrics)
  double sps = 0;
};

json cell_record(const Cell& c) {
  json axes = json::array();
  for (const auto& [name, value] : c.axes) axes.push_back({name, value});
  return {{"id", c.id},
          {"label", c.label},
          {"axes", axes},
          {"seed", c.seed},
          {"dir", c.dir},
          {"experiment", c.experiment},
          {"overrides", c.overrides},
          {"env_steps", c.env_steps},
          {"episodes", c.episodes},
          {"identity", runner::experiment_identity(c.config)}};
}

json report_record(const ReportOptions& r) {
  json j = {{"metric", r.metric},
            {"higher_is_better", r.higher_is_better},
            {"budgets", r.budgets},
            {"threshold_metric", r.threshold_metric},
            {"bootstrap_resamples", r.bootstrap_resamples}};
  j["threshold"] = r.threshold ? json(*r.threshold) : json(nullptr);
  return j;
}

// An existing suite directory may only gain cells or raise budgets.
void check_compatible(const json& before, const Suite& suite, const std::string& dir) {
  std::map<std::string, const Cell*> now;
  for (const Cell& c : suite.cells) now[c.id] = &c;
  for (const json& old : before.at("cells")) {
    const std::string id = old.at("id").get<std::string>();
    auto it = now.find(id);
    if (it == now.end())
      throw UserError(fmt::format(
          "\"{}\" holds a suite with cell {}, which this suite file no longer has; only added "
          "cells and raised budgets can continue a suite: use another --out.",
          dir, id));
    const Cell& c = *it->second;
    // Keys added to the framework since the suite started do not count (as for checkpoints).
    const json identity =
        runner::without_keys_absent_from(runner::experiment_identity(c.config), old.at("identity"));
    if (identity != old.at("identity"))
      throw UserError(fmt::format(
          "\"{}\" holds cell {} with a different experiment config ({} changed); only added "
          "cells and raised budgets can continue a suite: use another --out.",
          dir, id, runner::first_differing_key(old.at("identity"), identity)));
    auto lowered = [&](const char* key, int64_t value) {
      int64_t was = old.at(key).get<int64_t>();
      return was != 0 && (value == 0 || value < was);  // 0: no episode budget
    };
    if (lowered("env_steps", c.env_steps) || lowered("episodes", c.episodes))
      throw UserError(fmt::format(
          "\"{}\" holds cell {} with larger budgets (train.env_steps {}, train.episodes {}) "
          "than this suite file's ({}, {}); budgets can only be raised: use another --out.",
          dir, id, old.at("env_steps").get<int64_t>(), old.at("episodes").get<int64_t>(),
          c.env_steps, c.episodes));
  }
}

// Whether the run in `run_dir` has finished the cell's budgets.
bool finished(const Cell& c, const fs::path& run_dir) {
  try {
    if (!fs::exists(run_dir / "summary.json")) return false;
    json summary = runner::read_json_file((run_dir / "summary.json").string());
    json config = runner::read_json_file((run_dir / "config.json").string());
    return summary.value("finished", false) &&
           config["train"]["env_steps"].get<int64_t>() == c.env_steps &&
           config["train"]["episodes"].get<int64_t>() == c.episodes;
  } catch (const std::exception&) {
    return false;
  }
}

// The last line of a file (a metrics row), without reading all of it.
std::string last_line(const fs::path& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  if (!in) return "";
  const std::streamoff size = in.tellg();
  const std::streamoff start = std::max<std::streamoff>(0, size - 8192);
  in.seekg(start);
  std::string tail(static_cast<size_t>(size - start), '\0');
  in.read(tail.data(), static_cast<std::streamsize>(tail.size()));
  while (!tail.empty() && tail.back() == '\n') tail.pop_back();
  size_t newline = tail.rfind('\n');
  return newline == std::string::npos ? (start == 0 ? tail : "") : tail.substr(newline + 1);
}

// The first line of a cell's log that says what went wrong.
std::string error_line(const fs::path& log) {
  std::ifstream in(log);
  std::string line, found, last;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    last = line;
    if (line.rfind("error:", 0) == 0 || line.rfind("stopped:", 0) == 0) found = line;
  }
  std::string out = found.empty() ? last : found;
  return out.size() > 300 ? out.substr(0, 300) + "..." : out;
}

pid_t spawn_cell(const std::vector<std::string>& args, const fs::path& log) {
  posix_spawn_file_actions_t files;
  posix_spawn_file_actions_init(&files);
  posix_spawn_file_actions_addopen(&files, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&files, STDOUT_FILENO, log.c_str(),
                                   O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&files, STDOUT_FILENO, STDERR_FILENO);
  posix_spawnattr_t attributes;
  posix_spawnattr_init(&attributes);
  // Its own process group: a Ctrl-C reaches the suite, which passes one SIGTERM on.
  posix_spawnattr_setpgroup(&attributes, 0);
  posix_spawnattr_setflags(&attributes, POSIX_SPAWN_SETPGROUP);
  std::vector<char*> argv;
  std::vector<std::string> storage = args;
  for (auto& a : storage) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  int error = posix_spawn(&pid, argv[0], &files, &attributes, argv.data(), environ);
  posix_spawn_file_actions_destroy(&files);
  posix_spawnattr_destroy(&attributes);
  if (error != 0)
    throw std::runtime_error(fmt::format("cannot start {}: {}", args[0], std::strerror(error)));
  register_child_group(pid);
  return pid;
}

class SuiteProgress {
 public:
  SuiteProgress(bool plain, bool quiet) : quiet_(quiet) {
    interactive_ = !plain && ::isatty(STDERR_FILENO);
  }
  void show(const std::string& line, bool force) {
    if (quiet_) return;
    const auto now = Clock::now();
    if (interactive_) {
      if (now - last_ < std::chrono::milliseconds(500) && !force) return;
      std::fprintf(stderr, "\r%s\x1b[K", line.c_str());
    } else {
      if (now - last_ < std::chrono::seconds(10) && !force) return;
      std::fprintf(stderr, "%s\n", line.c_str());
    }
    std::fflush(stderr);
    last_ = now;
    drawn_ = interactive_;
  }
  void note(const std::string& text) {
    if (quiet_) return;
    if (drawn_) std::fprintf(stderr, "\r\x1b[K");
    std::fprintf(stderr, "%s\n", text.c_str());
    drawn_ = false;
  }
  void finish() {
    if (drawn_) std::fprintf(stderr, "\n");
    drawn_ = false;
  }

 private:
  bool quiet_, interactive_ = false, drawn_ = false;
  Clock::time_point last_{};
};

// The command that runs (or resumes) a cell into its run directory. A resumed cell takes
// the suite file's budgets and checkpoint settings as they are now (neither changes its
// numbers), so a suite edited to keep fewer checkpoints keeps fewer in its unfinished cells.
std::vector<std::string> cell_command(const Cell& c, const fs::path& run_dir, bool resume,
                                      const std::string& utopia) {
  std::vector<std::string> args = {utopia};
  if (resume) {
    const nlohmann::json& checkpoint = c.config.at("checkpoint");
    const auto milestones = checkpoint.at("keep_steps").get<std::vector<int64_t>>();
    args.insert(
        args.end(),
        {"resume", run_dir.string(), "--quiet", "--env-steps", std::to_string(c.env_steps),
         "--episodes", std::to_string(c.episodes), "--checkpoint-interval",
         checkpoint.at("interval").dump(), "--checkpoint-keep", checkpoint.at("keep").dump(),
         "--checkpoint-keep-steps", fmt::format("{}", fmt::join(milestones, ","))});
  } else {
    fs::create_directories(run_dir.parent_path());
    args.insert(args.end(), {"run", c.experiment, "--out", run_dir.string(), "--quiet", "--seed",
                             std::to_string(c.seed)});
    for (const auto& o : c.overrides) args.insert(args.end(), {"--set", o});
  }
  return args;
}

std::string shell_quoted(const std::string& s) {
  std::string out = "'";
  for (char ch : s) out += ch == '\'' ? std::string("'\\''") : std::string(1, ch);
  return out + "'";
}

// Runs a command, returning its exit code and what it printed (stdout and stderr).
std::pair<int, std::string> run_capturing(const std::vector<std::string>& args) {
  int pipe_fds[2];
  if (::pipe(pipe_fds) != 0)
    throw std::runtime_error(std::string("pipe(): ") + std::strerror(errno));
  posix_spawn_file_actions_t files;
  posix_spawn_file_actions_init(&files);
  posix_spawn_file_actions_addopen(&files, STDIN_FILENO, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_adddup2(&files, pipe_fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&files, pipe_fds[1], STDERR_FILENO);
  posix_spawn_file_actions_addclose(&files, pipe_fds[0]);
  std::vector<std::string> storage = args;
  std::vector<char*> argv;
  for (auto& a : storage) argv.push_back(a.data());
  argv.push_back(nullptr);
  pid_t pid = -1;
  const int error = posix_spawnp(&pid, argv[0], &files, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&files);
  ::close(pipe_fds[1]);
  if (error != 0) {
    ::close(pipe_fds[0]);
    throw std::runtime_error(fmt::format("cannot start {}: {} (is Slurm installed here?)", args[0],
                                         std::strerror(error)));
  }
  std::string output;
  char buffer[4096];
  for (ssize_t n; (n = ::read(pipe_fds[0], buffer, sizeof(buffer))) != 0;) {
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) break;
    output.append(buffer, static_cast<size_t>(n));
  }
  ::close(pipe_fds[0]);
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  return {WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status), output};
}

// A Slurm task's part of a suite: one cell, in the foreground, with the local rules.
BenchResult run_one_cell(const BenchOptions& options, const Suite& suite, const fs::path& dir) {
  BenchResult result;
  result.dir = dir.string();
  const fs::path record = dir / "suite.json";
  if (!fs::exists(record))
    throw UserError(fmt::format(
        "--cell needs a suite directory that utopia bench prepared (--launcher slurm does): "
        "\"{}\" has no suite.json.",
        dir.string()));
  check_compatible(runner::read_json_file(record.string()), suite, dir);
  const int n = static_cast<int>(suite.cells.size());
  if (options.cell >= n)
    throw UserError(
        fmt::format("--cell {}: the suite has {} cells (0 to {}).", options.cell, n, n - 1));
  const Cell& c = suite.cells[static_cast<size_t>(options.cell)];
  const fs::path run_dir = dir / c.dir;
  if (finished(c, run_dir)) {
    result.done = 1;
    return result;
  }
  const pid_t pid =
      spawn_cell(cell_command(c, run_dir, fs::exists(run_dir / "config.json"), options.utopia),
                 dir / "logs" / (slug(c.id) + ".txt"));
  bool passed_stop = false;
  int status = 0;
  for (;;) {
    if (stop_requested() && !passed_stop) {  // Slurm's SIGTERM at the time limit or scancel
      ::kill(pid, SIGTERM);
      passed_stop = true;
    }
    if (::waitpid(pid, &status, WNOHANG) == pid) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  forget_child_group(pid);
  result.cell_exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  result.stopped = passed_stop;
  if (result.cell_exit_code == 0 && finished(c, run_dir))
    result.done = 1;
  else if (passed_stop)
    result.left = 1;
  else
    result.failed = 1;
  return result;
}

// Submits the cells not yet done as one Slurm job array; task i runs cell i (--cell).
BenchResult submit_to_slurm(const BenchOptions& options, const Suite& suite, const fs::path& dir,
                            const std::vector<bool>& done) {
  BenchResult result;
  result.dir = dir.string();
  std::string indices;
  for (size_t i = 0; i < done.size(); ++i) {
    if (done[i]) {
      ++result.done;
      continue;
    }
    indices += (indices.empty() ? "" : ",") + std::to_string(i);
    ++result.submitted;
  }
  if (result.submitted == 0) return result;
  fs::create_directories(dir / "slurm");
  const fs::path script = fs::absolute(dir / "slurm" / "cell.sh");
  std::string line = "exec " + shell_quoted(options.utopia) + " bench " +
                     shell_quoted(fs::absolute(options.suite).string()) + " --out " +
                     shell_quoted(fs::absolute(dir).string()) + " --preset " +
                     shell_quoted(options.preset);
  for (const auto& set : options.sets) line += " --set " + shell_quoted(set);
  line += " --cell \"$SLURM_ARRAY_TASK_ID\" --quiet\n";
  write_file_atomically(
      script.string(),
      "#!/bin/sh\n# Written by utopia bench --launcher slurm: array task i runs cell i "
      "of the suite\n# (utopia bench SUITE --list orders them), with the local rules "
      "for finished and\n# resumed cells. Its log: logs/<cell>.txt.\n" +
          line);
  fs::permissions(script, fs::perms::owner_all | fs::perms::group_read | fs::perms::others_read);
  std::vector<std::string> args = {
      "sbatch",
      "--parsable",
      "--job-name=utopia-" + fs::path(options.suite).stem().string(),
      "--array=" + indices,
      "--ntasks=1",
      "--cpus-per-task=1",
      "--output=" + fs::absolute(dir / "logs").string() + "/slurm-%A_%a.txt"};
  args.insert(args.end(), options.slurm_args.begin(), options.slurm_args.end());
  args.push_back(script.string());
  const auto [code, output] = run_capturing(args);
  std::string text = output;
  while (!text.empty() && (text.back() == '\n' || text.back() == '\r')) text.pop_back();
  if (code != 0)
    throw std::runtime_error(
        fmt::format("sbatch refused the job array (exit code {}): {}", code, text));
  result.slurm_job = text.substr(text.rfind('\n') == std::string::npos ? 0 : text.rfind('\n') + 1);
  result.slurm_job = result.slurm_job.substr(0, result.slurm_job.find(';'));  // "id;cluster"
  const fs::path submissions = dir / "slurm" / "submitted.json";
  json all = fs::exists(submissions) ? runner::read_json_file(submissions.string()) : json::array();
  all.push_back({{"job", result.slurm_job}, {"array", indices}, {"sbatch", args}});
  runner::write_json_file(submissions.string(), all);
  return result;
}

void write_status(const fs::path& dir, const std::vector<CellRun>& runs) {
  json cells = json::array();
  for (const CellRun& r : runs) {
    const char* state = r.state == CellState::kDone      ? "done"
                        : r.state == CellState::kFailed  ? "failed"
                        : r.state == CellState::kRunning ? "running"
                                                         : "pending";
    json j = {{"id", r.cell->id}, {"state", state}};
    if (r.state == CellState::kFailed) {
      j["exit_code"] = r.exit_code;
      j["error"] = r.error;
    }
    cells.push_back(j);
  }
  runner::write_json_file((dir / "status.json").string(), {{"cells", cells}});
}

}  // namespace

BenchResult run_bench(const BenchOptions& options) {
  Suite suite = load_suite(options.suite, options.sets, options.preset);
  BenchResult result;
  result.dir =
      options.out.empty()
          ? (fs::path("bench") / (fs::path(options.suite).stem().string() + "-" + options.preset))
                .string()
          : options.out;
  const fs::path dir = result.dir;
  if (fs::exists(dir) && !fs::is_directory(dir))
    throw UserError(fmt::format("--out \"{}\" is a file, not a directory.", dir.string()));
  if (options.cell >= 0) return run_one_cell(options, suite, dir);
  fs::create_directories(dir / "logs");
  runner::RunDirLock lock(dir.string());
  const fs::path record = dir / "suite.json";
  if (fs::exists(record)) check_compatible(runner::read_json_file(record.string()), suite, dir);
  json cells = json::array();
  for (const Cell& c : suite.cells) cells.push_back(cell_record(c));
  runner::write_json_file(record.string(), {{"suite", fs::absolute(options.suite).string()},
                                            {"description", suite.description},
                                            {"preset", suite.preset},
                                            {"report", report_record(suite.report)},
                                            {"cells", cells}});

  std::vector<CellRun> runs;
  for (const Cell& c : suite.cells) {
    CellRun r;
    r.cell = &c;
    const fs::path run_dir = dir / c.dir;
    if (finished(c, run_dir)) {
      r.state = CellState::kDone;
    } else {
      r.resume = fs::exists(run_dir / "config.json");
    }
    runs.push_back(r);
  }
  if (options.launcher == Launcher::slurm) {
    std::vector<bool> done;
    for (const CellRun& r : runs) done.push_back(r.state == CellState::kDone);
    return submit_to_slurm(options, suite, dir, done);
  }
  const int jobs = options.jobs > 0
                       ? options.jobs
                       : std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
  SuiteProgress progress(options.plain_progress, options.quiet);
  const int already = static_cast<int>(std::count_if(
      runs.begin(), runs.end(), [](const CellRun& r) { return r.state == CellState::kDone; }));
  progress.note(fmt::format("bench {} ({} preset): {} cells, {} already done, {} at a time, in {}",
                            options.suite, suite.preset, runs.size(), already, jobs, dir.string()));
  write_status(dir, runs);

  const auto start = Clock::now();
  int64_t steps_at_start = 0;
  bool passed_stop = false;
  for (;;) {
    const bool stopping = stop_requested();
    if (stopping && !passed_stop) {
      for (CellRun& r : runs)
        if (r.state == CellState::kRunning) ::kill(r.pid, SIGTERM);
      passed_stop = true;
      progress.note("stopping: every running cell saves its checkpoint");
    }
    int running = 0;
    for (const CellRun& r : runs) running += r.state == CellState::kRunning;
    // Start cells while there is room.
    for (CellRun& r : runs) {
      if (stopping || running >= jobs) break;
      if (r.state != CellState::kPending) continue;
      const Cell& c = *r.cell;
      r.pid = spawn_cell(cell_command(c, dir / c.dir, r.resume, options.utopia),
                         dir / "logs" / (slug(c.id) + ".txt"));
      r.state = CellState::kRunning;
      ++running;
      write_status(dir, runs);
    }
    // Reap the cells that ended.
    bool changed = false;
    for (CellRun& r : runs) {
      if (r.state != CellState::kRunning) continue;
      int status = 0;
      if (::waitpid(r.pid, &status, WNOHANG) != r.pid) continue;
      forget_child_group(r.pid);
      changed = true;
      const Cell& c = *r.cell;
      r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
      if (r.exit_code == 0 && finished(c, dir / c.dir)) {
        r.state = CellState::kDone;
      } else if (stopping && (r.exit_code == kExitStopped || r.exit_code == kExitStoppedAtOnce)) {
        r.state = CellState::kPending;  // resumed by the next bench
        r.resume = true;
      } else {
        r.state = CellState::kFailed;
        r.error = error_line(dir / "logs" / (slug(c.id) + ".txt"));
        progress.note(fmt::format("cell {} failed (exit code {}): {}", c.id, r.exit_code, r.error));
      }
    }
    if (changed) write_status(dir, runs);
    running = 0;
    int done = 0, failed = 0, pending = 0;
    double sps = 0;
    int64_t steps = 0, budget = 0;
    for (CellRun& r : runs) {
      running += r.state == CellState::kRunning;
      done += r.state == CellState::kDone;
      failed += r.state == CellState::kFailed;
      pending += r.state == CellState::kPending;
      budget += r.cell->env_steps;
      if (r.state == CellState::kDone) {
        steps += r.cell->env_steps;
      } else if (r.state == CellState::kRunning) {
        try {
          json row = json::parse(last_line(dir / r.cell->dir / "metrics.jsonl"));
          r.steps = row.value("env_steps", int64_t{0});
          r.sps = row.value("charts/SPS", 0.0);
        } catch (const std::exception&) {
        }
        steps += r.steps;
        sps += r.sps;
      } else {
        steps += r.steps;
      }
    }
    if (steps_at_start == 0) steps_at_start = std::max<int64_t>(steps, 1);
    const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    const double rate = elapsed > 0 ? static_cast<double>(steps - steps_at_start) / elapsed : 0;
    std::string eta =
        rate > 0 && !stopping ? format_duration(static_cast<double>(budget - steps) / rate) : "?";
    progress.show(fmt::format("bench: {} done, {} running, {} failed, {} left | {:.0f} env "
                              "steps/s | ETA {}",
                              done, running, failed, pending, sps, eta),
                  changed);
    if (running == 0 && (stopping || pending == 0)) {
      result.done = done;
      result.failed = failed;
      result.left = pending;
      result.stopped = stopping;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  progress.finish();
  if (!result.stopped) result.report = write_report(dir.string());
  return result;
}

}  // namespace utopia::bench
