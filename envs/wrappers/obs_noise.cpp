#include "envs/wrappers/wrapper.h"
#include "utopia/core/rng.h"

namespace utopia::envs {

ObsNoise::ObsNoise(std::unique_ptr<Env> inner, ObsNoiseOptions options, uint64_t salt)
    : Wrapper(std::move(inner)), options_(options), salt_(salt) {
  noise_.resize(static_cast<size_t>(spec_.n_agents * spec_.obs_dim));
}

void ObsNoise::draw() {
  std::normal_distribution<float> normal(0.0f, static_cast<float>(options_.sigma));
  for (float& e : noise_) e = normal(rng_);
}

void ObsNoise::on_reset(uint64_t seed) {
  rng_.seed(derive_seed(seed, salt_));
  draw();
}

void ObsNoise::on_step(const int64_t* /*actions*/) { draw(); }

void ObsNoise::write_obs(float* out) const {
  inner_->write_obs(out);
  for (size_t i = 0; i < noise_.size(); ++i) out[i] += noise_[i];
}

}  // namespace utopia::envs
