#include "utopia/bench/stats.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <stdexcept>

namespace utopia::bench {

double mean(const std::vector<double>& x) {
  if (x.empty()) throw std::invalid_argument("the mean of no values");
  return std::accumulate(x.begin(), x.end(), 0.0) / static_cast<double>(x.size());
}

double standard_deviation(const std::vector<double>& x) {
  if (x.size() < 2) return 0.0;
  const double m = mean(x);
  double sum = 0.0;
  for (double v : x) sum += (v - m) * (v - m);
  return std::sqrt(sum / static_cast<double>(x.size() - 1));
}

double interquartile_mean(std::vector<double> x) {
  if (x.empty()) throw std::invalid_argument("the IQM of no values");
  std::sort(x.begin(), x.end());
  const size_t cut = x.size() / 4;
  return mean(std::vector<double>(x.begin() + static_cast<std::ptrdiff_t>(cut),
                                  x.end() - static_cast<std::ptrdiff_t>(cut)));
}

double percentile(std::vector<double> x, double q) {
  if (x.empty()) throw std::invalid_argument("a percentile of no values");
  std::sort(x.begin(), x.end());
  const double rank = q / 100.0 * static_cast<double>(x.size() - 1);
  const size_t below = static_cast<size_t>(std::floor(rank));
  const size_t above = std::min(below + 1, x.size() - 1);
  const double fraction = rank - static_cast<double>(below);
  return x[below] + fraction * (x[above] - x[below]);
}

Interval bootstrap_iqm_interval(const std::vector<std::vector<double>>& scores_per_task,
                                int resamples, const IndexDraw& draw, double level) {
  std::vector<double> iqms;
  iqms.reserve(static_cast<size_t>(resamples));
  std::vector<double> pooled;
  for (int r = 0; r < resamples; ++r) {
    pooled.clear();
    for (const auto& task : scores_per_task)
      for (size_t i = 0; i < task.size(); ++i) pooled.push_back(task[draw(task.size())]);
    iqms.push_back(interquartile_mean(pooled));
  }
  const double tail = (1.0 - level) / 2.0 * 100.0;
  return {percentile(iqms, tail), percentile(iqms, 100.0 - tail)};
}

Interval bootstrap_iqm_interval(const std::vector<std::vector<double>>& scores_per_task,
                                int resamples, uint64_t seed, double level) {
  std::mt19937_64 generator(seed);
  // Not std::uniform_int_distribution: its draws differ between standard libraries.
  IndexDraw draw = [&generator](size_t n) {
    return static_cast<size_t>(generator() % static_cast<uint64_t>(n));
  };
  return bootstrap_iqm_interval(scores_per_task, resamples, draw, level);
}

namespace {
// The index of the first point that reaches `threshold`; curve.size() if none does.
size_t first_at_threshold(const std::vector<std::pair<int64_t, double>>& curve, double threshold,
                          bool higher_is_better) {
  size_t i = 0;
  while (i < curve.size() &&
         !(higher_is_better ? curve[i].second >= threshold : curve[i].second <= threshold))
    ++i;
  return i;
}
}  // namespace

std::optional<int64_t> steps_to_threshold(const std::vector<std::pair<int64_t, double>>& curve,
                                          double threshold, bool higher_is_better) {
  const size_t first = first_at_threshold(curve, threshold, higher_is_better);
  if (first == curve.size()) return std::nullopt;
  return curve[first].first;
}

std::optional<double> worst_after_threshold(const std::vector<std::pair<int64_t, double>>& curve,
                                            double threshold, bool higher_is_better,
                                            int64_t up_to) {
  std::optional<double> worst;
  for (size_t i = first_at_threshold(curve, threshold, higher_is_better) + 1; i < curve.size();
       ++i) {
    if (up_to != 0 && curve[i].first > up_to) break;
    const double v = curve[i].second;
    if (!worst || (higher_is_better ? v < *worst : v > *worst)) worst = v;
  }
  return worst;
}

}  // namespace utopia::bench
