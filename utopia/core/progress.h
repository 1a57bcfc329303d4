// The progress line of long work: env steps, SPS, ETA and the last evaluation.
// On a terminal it redraws one line; elsewhere (a pipe, a file, CI=true) it prints
// plain lines at a fixed period.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>

namespace utopia {

struct ProgressOptions {
  std::string label;           // shown first on the line
  int64_t total_steps = 0;     // the budget
  int64_t total_episodes = 0;  // an episode budget as well (0: none); whichever ends first
  double plain_period_s = 10;  // period of plain lines when not interactive
  bool force_plain = false;    // never redraw (tests, --quiet pipes)
  bool silent = false;         // print nothing
};

class ProgressLine {
 public:
  explicit ProgressLine(ProgressOptions options);
  // `sps` covers this process only; the ETA follows from it.
  void update(int64_t steps, int64_t episodes, double sps, const std::string& last_eval);
  void finish();
  // Clears a redrawn line before other output goes to stderr.
  void clear();

 private:
  ProgressOptions options_;
  bool interactive_ = false;
  bool drawn_ = false;
  std::chrono::steady_clock::time_point last_print_;
  bool printed_once_ = false;
};

// "1:02:03" / "4:05"
std::string format_duration(double seconds);

}  // namespace utopia
