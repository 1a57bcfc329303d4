// Few-seed statistics the way the field reports them (Agarwal et al., "Deep RL at the
// Edge of the Statistical Precipice", NeurIPS 2021, and its rliable library): the
// interquartile mean and a percentile confidence interval from a stratified bootstrap
// (seeds resampled with replacement within each task).
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <utility>
#include <vector>

namespace utopia::bench {

double mean(const std::vector<double>& x);
// Sample standard deviation (n - 1); 0 for fewer than two values.
double standard_deviation(const std::vector<double>& x);
// scipy.stats.trim_mean(x, 0.25): the mean after cutting floor(n / 4) values from each end.
double interquartile_mean(std::vector<double> x);
// numpy.percentile's default (linear interpolation between order statistics), q in [0, 100].
double percentile(std::vector<double> x, double q);

struct Interval {
  double low = 0, high = 0;
};

// Draws an index in [0, n): the bootstrap's source of randomness.
using IndexDraw = std::function<size_t(size_t n)>;

// 95% (or `level`) percentile interval of the IQM over `resamples` stratified bootstrap
// resamples: each task's scores (its seeds) are resampled with replacement, the
// resampled scores of all tasks pooled, and their IQM taken.
Interval bootstrap_iqm_interval(const std::vector<std::vector<double>>& scores_per_task,
                                int resamples, const IndexDraw& draw, double level = 0.95);
// The same with a seeded 64-bit Mersenne Twister.
Interval bootstrap_iqm_interval(const std::vector<std::vector<double>>& scores_per_task,
                                int resamples, uint64_t seed, double level = 0.95);

// The first env step of a curve ((env steps, value) in order) at which the value reaches
// `threshold` (>= when higher is better, <= otherwise); none if it never does.
std::optional<int64_t> steps_to_threshold(const std::vector<std::pair<int64_t, double>>& curve,
                                          double threshold, bool higher_is_better);

// The worst value after the curve first reaches `threshold` (the lowest when higher is
// better, the highest otherwise) over the points that follow it up to env step `up_to`
// (all of them when 0); none if it never reaches it or no point follows. A curve's
// stability once learned: issue 16's "no evaluation below 0.7 after the first 0.9".
std::optional<double> worst_after_threshold(const std::vector<std::pair<int64_t, double>>& curve,
                                            double threshold, bool higher_is_better,
                                            int64_t up_to = 0);

}  // namespace utopia::bench
