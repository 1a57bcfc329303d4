#include <cmath>

#include "envs/wrappers/wrapper.h"

namespace utopia::envs {

Distractors::Distractors(std::unique_ptr<Env> inner, DistractorsOptions options, uint64_t salt)
    : AddedFeaturesWrapper(std::move(inner), options.k, "distractor", salt), options_(options) {}

void Distractors::reset_features(std::mt19937_64& rng) {
  std::normal_distribution<float> normal(0.0f, 1.0f);  // the stationary distribution
  for (float& f : features_) f = normal(rng);
}

void Distractors::step_features(const int64_t* /*actions: irrelevant by design*/,
                                std::mt19937_64& rng) {
  std::normal_distribution<float> normal(0.0f, 1.0f);
  const auto rho = static_cast<float>(options_.rho);
  const float innovation = std::sqrt(1.0f - rho * rho);
  for (float& f : features_) f = rho * f + innovation * normal(rng);
}

}  // namespace utopia::envs
