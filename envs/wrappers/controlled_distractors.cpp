#include <algorithm>

#include "envs/wrappers/wrapper.h"

namespace utopia::envs {

ControlledDistractors::ControlledDistractors(std::unique_ptr<Env> inner,
                                             ControlledDistractorsOptions options, uint64_t salt)
    : AddedFeaturesWrapper(std::move(inner), options.k, "controlled_distractor", salt),
      options_(options) {
  std::mt19937_64 map_rng(options_.map_seed);
  std::uniform_real_distribution<float> move(-static_cast<float>(options_.max_step),
                                             static_cast<float>(options_.max_step));
  step_map_.resize(static_cast<size_t>(spec_.n_actions * k_));
  for (float& m : step_map_) m = move(map_rng);
}

void ControlledDistractors::reset_features(std::mt19937_64& rng) {
  std::uniform_real_distribution<float> uniform(-1.0f, 1.0f);
  for (float& f : features_) f = uniform(rng);
}

void ControlledDistractors::step_features(const int64_t* actions, std::mt19937_64& /*rng*/) {
  for (int i = 0; i < spec_.n_agents; ++i) {
    const float* move = step_map_.data() + actions[i] * k_;
    for (int j = 0; j < k_; ++j) {
      float& f = features_[static_cast<size_t>(i * k_ + j)];
      f = std::clamp(f + move[j], -1.0f, 1.0f);
    }
  }
}

}  // namespace utopia::envs
