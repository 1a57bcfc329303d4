// An exponential moving average of a set of modules' parameters (Polyak averaging), kept
// beside the modules, and a scope in which the modules compute with the average instead.
// Model-based greedy acting uses it (behaviour.greedy_weights = average or actor_average):
// the argmax of a near-deterministic actor flips with single updates, the average's moves
// slowly.
// Buffers (running statistics) are not averaged: inside the scope they are the live ones.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <torch/nn/module.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>

namespace utopia::algos {

class WeightAverage {
 public:
  WeightAverage() = default;
  // The parameters of `modules`, in order; the average starts as a copy of them.
  explicit WeightAverage(const std::vector<torch::nn::Module*>& modules);

  // average <- decay * average + (1 - decay) * parameters; the first update copies them,
  // so the average does not carry the initial weights.
  void update(double decay);
  int64_t updates() const { return updates_; }

  // While alive, the modules' parameters hold the average (storage swapped, O(1) per
  // tensor; optimisers keep their references). No update() meanwhile. With `only`, just the
  // parameters of those modules (each one of the averaged modules or a submodule of one)
  // hold the average; the others stay live.
  class Scope {
   public:
    explicit Scope(WeightAverage& average);
    Scope(WeightAverage& average, const std::vector<torch::nn::Module*>& only);
    ~Scope();
    Scope(const Scope&) = delete;
    Scope& operator=(const Scope&) = delete;

   private:
    WeightAverage& average_;
  };

  void save(torch::serialize::OutputArchive& archive, const std::string& key) const;
  // False when `archive` has no average under `key` (a checkpoint of an earlier build):
  // the average then restarts from the parameters at the next update. Throws when the
  // stored average does not match the parameters' shapes.
  bool load(torch::serialize::InputArchive& archive, const std::string& key);

 private:
  // Exchanges the storage of parameters_[i] and average_[i] for each i in `indices`.
  void swap(const std::vector<size_t>& indices);
  // The indices of `modules`' parameters in parameters_; throws for one not averaged.
  std::vector<size_t> indices_of(const std::vector<torch::nn::Module*>& modules) const;

  std::vector<torch::Tensor> parameters_;  // the modules' own tensors
  std::vector<torch::Tensor> average_;
  int64_t updates_ = 0;
  std::vector<size_t> swapped_;  // inside a Scope: the tensors it swapped (never empty)
};

}  // namespace utopia::algos
