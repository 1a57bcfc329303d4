#include "utopia/runner/evaluate.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <fmt/format.h>

#include "utopia/core/errors.h"
#include "utopia/core/rng.h"
#include "utopia/core/stop_signal.h"
#include "utopia/data/episode_batch.h"
#include "utopia/runner/episode_runner.h"

namespace utopia::runner {

uint64_t eval_seed(uint64_t run_seed) { return derive_seed(run_seed, stream_id("eval")); }

EvalResult evaluate(algos::Algorithm& algorithm, const envs::EnvMaker& make_env, int episodes,
                    uint64_t seed) {
  return Evaluator(make_env, episodes, seed, /*interruptible=*/true).evaluate(algorithm);
}

Evaluator::Evaluator(envs::EnvMaker make_env, int episodes, uint64_t seed, bool interruptible)
    : make_env_(std::move(make_env)),
      episodes_(episodes),
      seed_(seed),
      interruptible_(interruptible) {}

Evaluator::~Evaluator() = default;

EvalResult Evaluator::evaluate(algos::Algorithm& algorithm) {
  constexpr int kMaxParallel = 32;
  const int episodes = episodes_;
  if (!runner_)
    runner_ = std::make_unique<EpisodeRunner>(make_env_, std::min(episodes, kMaxParallel), seed_);
  EpisodeRunner& runner = *runner_;
  // Episode indices restart at 0: every evaluation plays the same episodes.
  runner.vector_env().set_episode_counters(
      std::vector<int64_t>(static_cast<size_t>(runner.vector_env().size()), 0));
  std::vector<envs::EpisodeStats> all;
  EvalResult r;
  data::EpisodeBatch record;
  const int64_t n = runner.spec().n_agents;
  while (static_cast<int>(all.size()) < episodes) {
    if (interruptible_ && stop_requested())
      throw Interrupted("evaluation stopped by a signal before its last episode; nothing written.");
    auto batch = runner.run(algorithm, 0, /*explore=*/false, keep_episodes_ ? &record : nullptr);
    all.insert(all.end(), batch.episodes.begin(), batch.episodes.end());
    if (!keep_episodes_) continue;
    if (static_cast<int>(batch.episodes.size()) != record.n_episodes)
      throw std::logic_error("Evaluator: a batch's episode stats do not match its record");
    const int64_t limit = record.shape.max_steps;
    for (int i = 0; i < record.n_episodes; ++i) {
      const auto& stats = batch.episodes[static_cast<size_t>(i)];
      EvalEpisode e;
      e.length = record.length[static_cast<size_t>(i)];
      e.won = stats.won;
      e.episode_return = stats.episode_return;
      const auto first = record.actions.begin() + static_cast<std::ptrdiff_t>(i * limit * n);
      e.actions.assign(first, first + static_cast<std::ptrdiff_t>(e.length * n));
      r.played.push_back(std::move(e));
    }
  }
  all.resize(static_cast<size_t>(episodes));
  if (keep_episodes_) r.played.resize(static_cast<size_t>(episodes));

  r.episodes = episodes;
  double sum = 0, sum_sq = 0, wins = 0, length = 0;
  for (const auto& e : all) {
    sum += e.episode_return;
    sum_sq += e.episode_return * e.episode_return;
    wins += e.won ? 1 : 0;
    length += e.length;
  }
  r.return_mean = sum / episodes;
  r.return_std = std::sqrt(std::max(0.0, sum_sq / episodes - r.return_mean * r.return_mean));
  r.length_mean = length / episodes;
  const envs::EnvSpec& spec = runner.spec();
  if (spec.reports_win) r.win_rate = wins / episodes;
  if (spec.reports_end_step) r.end_step_mean = r.length_mean;
  return r;
}

std::string played_episodes_csv(const std::vector<EvalEpisode>& played, int64_t n_agents) {
  std::string out = "episode,won,length,return,step,agent,action\n";
  for (size_t k = 0; k < played.size(); ++k) {
    const EvalEpisode& e = played[k];
    for (int64_t t = 0; t < e.length; ++t)
      for (int64_t i = 0; i < n_agents; ++i)
        out +=
            fmt::format("{},{},{},{:.6g},{},{},{}\n", k, e.won ? 1 : 0, e.length, e.episode_return,
                        t, i, e.actions[static_cast<size_t>(t * n_agents + i)]);
  }
  return out;
}

}  // namespace utopia::runner
