#include "envs/wrappers/wrapper.h"

#include <algorithm>

#include "utopia/core/rng.h"

namespace utopia::envs {

AddedFeaturesWrapper::AddedFeaturesWrapper(std::unique_ptr<Env> inner, int k,
                                           const std::string& feature_prefix, uint64_t salt)
    : Wrapper(std::move(inner)), k_(k), salt_(salt) {
  inner_obs_dim_ = spec_.obs_dim;
  int n = spec_.n_agents;
  features_.assign(static_cast<size_t>(n * k_), 0.0f);
  inner_obs_.resize(static_cast<size_t>(n * inner_obs_dim_));
  for (int j = 0; j < k_; ++j) {
    spec_.noise_obs_features.push_back(spec_.obs_dim + j);
    spec_.obs_features.push_back(feature_prefix + std::to_string(j));
  }
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < k_; ++j)
      spec_.state_features.push_back("agent" + std::to_string(i) + "_" + feature_prefix +
                                     std::to_string(j));
  spec_.obs_dim += k_;
  spec_.state_dim += n * k_;
}

void AddedFeaturesWrapper::on_reset(uint64_t seed) {
  rng_.seed(derive_seed(seed, salt_));
  reset_features(rng_);
}

void AddedFeaturesWrapper::on_step(const int64_t* actions) { step_features(actions, rng_); }

void AddedFeaturesWrapper::write_obs(float* out) const {
  inner_->write_obs(inner_obs_.data());
  for (int i = 0; i < spec_.n_agents; ++i) {
    const float* src = inner_obs_.data() + i * inner_obs_dim_;
    float* dst = out + i * spec_.obs_dim;
    std::copy(src, src + inner_obs_dim_, dst);
    std::copy(features_.begin() + i * k_, features_.begin() + (i + 1) * k_, dst + inner_obs_dim_);
  }
}

void AddedFeaturesWrapper::write_state(float* out) const {
  inner_->write_state(out);
  std::copy(features_.begin(), features_.end(), out + (spec_.state_dim - spec_.n_agents * k_));
}

}  // namespace utopia::envs
