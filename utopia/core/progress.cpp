#include "utopia/core/progress.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include <fmt/format.h>

namespace utopia {

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  auto s = static_cast<int64_t>(seconds + 0.5);
  if (s >= 3600) return fmt::format("{}:{:02d}:{:02d}", s / 3600, (s / 60) % 60, s % 60);
  return fmt::format("{}:{:02d}", s / 60, s % 60);
}

ProgressLine::ProgressLine(ProgressOptions options) : options_(std::move(options)) {
  const char* ci = std::getenv("CI");
  bool in_ci = ci && *ci && std::strcmp(ci, "false") != 0 && std::strcmp(ci, "0") != 0;
  interactive_ = !options_.force_plain && !in_ci && ::isatty(STDERR_FILENO);
  last_print_ = std::chrono::steady_clock::now();
}

void ProgressLine::update(int64_t steps, int64_t episodes, double sps,
                          const std::string& last_eval) {
  if (options_.silent) return;
  auto now = std::chrono::steady_clock::now();
  double since = std::chrono::duration<double>(now - last_print_).count();
  double period = interactive_ ? 0.25 : options_.plain_period_s;
  if (printed_once_ && since < period) return;
  last_print_ = now;
  printed_once_ = true;
  double eta = sps > 0 ? static_cast<double>(options_.total_steps - steps) / sps : NAN;
  double done =
      static_cast<double>(steps) / static_cast<double>(std::max<int64_t>(1, options_.total_steps));
  std::string budget = fmt::format("{}/{} steps", steps, options_.total_steps);
  if (options_.total_episodes > 0) {
    const double episode_done =
        static_cast<double>(episodes) / static_cast<double>(options_.total_episodes);
    budget += fmt::format(", {}/{} episodes", episodes, options_.total_episodes);
    if (episode_done > done && episodes > 0 && sps > 0) {  // the episode budget ends first
      const double elapsed = static_cast<double>(steps) / sps;
      eta = elapsed * (1.0 - episode_done) / episode_done;
      done = episode_done;
    }
  }
  std::string line =
      fmt::format("[{}] {} ({:.0f}%)  {:.0f} SPS  ETA {}{}", options_.label, budget, 100.0 * done,
                  sps, format_duration(eta), last_eval.empty() ? "" : "  eval: " + last_eval);
  if (interactive_) {
    std::fprintf(stderr, "\r\033[K%s", line.c_str());
    drawn_ = true;
  } else {
    std::fprintf(stderr, "%s\n", line.c_str());
  }
  std::fflush(stderr);
}

void ProgressLine::clear() {
  if (drawn_) {
    std::fprintf(stderr, "\r\033[K");
    std::fflush(stderr);
    drawn_ = false;
  }
}

void ProgressLine::finish() {
  if (drawn_) {
    std::fprintf(stderr, "\n");
    std::fflush(stderr);
    drawn_ = false;
  }
}

}  // namespace utopia
