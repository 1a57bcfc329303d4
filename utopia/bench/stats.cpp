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

std::optional<int64_t> steps_to_threshold(const std::vector<std::pair<int64_t, double>>& curve,
                                          double threshold, bool higher_is_better) {
  for (const auto& [steps, value] : curve)
    if (higher_is_better ? value >= threshold : value <= threshold) return steps;
  return std::nullopt;
}

std::optional<double> worst_after_threshold(const std::vector<std::pair<int64_t, double>>& curve,
                                            double threshold, bool higher_is_better,
                                            int64_t up_to) {
  auto reaches = [&](double v) { return higher_is_better ? v >= threshold : v <= threshold; };
  auto worse = [&](double v, double than) { return higher_is_better ? v < than : v > than; };
  size_t first = 0;
  while (first < curve.size() && !reaches(curve[first].second)) ++first;
  std::optional<double> worst;
  for (size_t i = first + 1; i < curve.size(); ++i) {
    if (up_to != 0 && curve[i].first > up_to) break;
    if (!worst || worse(curve[i].second, *worst)) worst = curve[i].second;
  }
  return worst;
}

}  // namespace utopia::bench
