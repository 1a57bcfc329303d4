// Noise wrappers: the task-irrelevant information UTOPIA is meant to filter out.
//
// Wrappers stack in the order the env config lists them. Each one that adds features
// appends k of them to every agent's observation and all agents' k features to the
// global state, so the model-free baselines face the same noise, and records the obs
// indices it added in spec().noise_obs_features.
#pragma once

#include <memory>
#include <random>
#include <string>
#include <vector>

#include "envs/env.h"

namespace utopia::envs {

// Forwards everything to the wrapped env (split phases included, so a wrapped external
// env still steps concurrently); subclasses add their work in on_reset() and on_step().
class Wrapper : public Env {
 public:
  const EnvSpec& spec() const override { return spec_; }
  void reset(uint64_t seed) final {
    begin_reset(seed);
    finish_reset();
  }
  StepResult step(const int64_t* actions) final {
    begin_step(actions);
    return finish_step();
  }
  void begin_reset(uint64_t seed) final {
    reset_seed_ = seed;
    inner_->begin_reset(seed);
  }
  void finish_reset() final {
    inner_->finish_reset();
    on_reset(reset_seed_);
  }
  void begin_step(const int64_t* actions) final {
    step_actions_.assign(actions, actions + spec_.n_agents);
    inner_->begin_step(actions);
  }
  StepResult finish_step() final {
    StepResult r = inner_->finish_step();
    on_step(step_actions_.data());
    return r;
  }
  void write_obs(float* out) const override { inner_->write_obs(out); }
  void write_state(float* out) const override { inner_->write_state(out); }
  void write_avail_actions(uint8_t* out) const override { inner_->write_avail_actions(out); }
  int episode_step() const override { return inner_->episode_step(); }
  const Env& innermost() const override { return inner_->innermost(); }

 protected:
  explicit Wrapper(std::unique_ptr<Env> inner) : inner_(std::move(inner)), spec_(inner_->spec()) {}
  // After the wrapped env has reset / stepped.
  virtual void on_reset(uint64_t seed) = 0;
  virtual void on_step(const int64_t* actions) = 0;

  std::unique_ptr<Env> inner_;
  EnvSpec spec_;

 private:
  uint64_t reset_seed_ = 0;
  std::vector<int64_t> step_actions_;
};

// Appends `k` features per agent; subclasses say how they evolve.
class AddedFeaturesWrapper : public Wrapper {
 public:
  void write_obs(float* out) const final;
  void write_state(float* out) const final;

  int features_per_agent() const { return k_; }
  const std::vector<float>& features() const { return features_; }  // n_agents x k

 protected:
  // `salt` separates the random streams of stacked wrappers.
  AddedFeaturesWrapper(std::unique_ptr<Env> inner, int k, const std::string& feature_prefix,
                       uint64_t salt);
  virtual void reset_features(std::mt19937_64& rng) = 0;
  virtual void step_features(const int64_t* actions, std::mt19937_64& rng) = 0;

  std::vector<float> features_;
  int k_;

 private:
  void on_reset(uint64_t seed) final;
  void on_step(const int64_t* actions) final;

  int inner_obs_dim_;
  uint64_t salt_;
  std::mt19937_64 rng_;
  mutable std::vector<float> inner_obs_;
};

struct DistractorsOptions {
  int k = 4;         // features per agent
  double rho = 0.9;  // AR(1) coefficient: f' = rho f + sqrt(1 - rho^2) eps
};

// Transition-irrelevant noise (the paper's y): independent AR(1) processes.
class Distractors final : public AddedFeaturesWrapper {
 public:
  Distractors(std::unique_ptr<Env> inner, DistractorsOptions options, uint64_t salt);

 private:
  void reset_features(std::mt19937_64& rng) override;
  void step_features(const int64_t* actions, std::mt19937_64& rng) override;
  DistractorsOptions options_;
};

struct ControlledDistractorsOptions {
  int k = 4;              // features per agent
  double max_step = 0.2;  // each action moves each feature by a fixed step in [-max_step, max_step]
  uint64_t map_seed = 0;  // seed of the fixed action -> step map
};

// Reward-irrelevant noise (the paper's z): features the agent's own action moves,
// through a fixed random map, with no effect on reward or the rest of the world.
// Features start uniform in [-1, 1] and stay clipped to it.
class ControlledDistractors final : public AddedFeaturesWrapper {
 public:
  ControlledDistractors(std::unique_ptr<Env> inner, ControlledDistractorsOptions options,
                        uint64_t salt);
  // step_map()[action * k + j]: the move of feature j under `action`.
  const std::vector<float>& step_map() const { return step_map_; }

 private:
  void reset_features(std::mt19937_64& rng) override;
  void step_features(const int64_t* actions, std::mt19937_64& rng) override;
  ControlledDistractorsOptions options_;
  std::vector<float> step_map_;
};

struct ObsNoiseOptions {
  double sigma = 0.1;  // scale of the Gaussian noise
};

// Gaussian noise added to every existing observation feature (the state stays clean,
// as a centralised critic's input would be). Drawn once per step, so reading the
// observation twice gives the same numbers.
class ObsNoise final : public Wrapper {
 public:
  ObsNoise(std::unique_ptr<Env> inner, ObsNoiseOptions options, uint64_t salt);
  void write_obs(float* out) const override;

 private:
  void on_reset(uint64_t seed) override;
  void on_step(const int64_t* actions) override;
  void draw();
  ObsNoiseOptions options_;
  uint64_t salt_;
  std::mt19937_64 rng_;
  std::vector<float> noise_;
};

}  // namespace utopia::envs
