// Small helpers for LibTorch archives: strings and std generators as byte tensors,
// and copying parameters between modules.
#pragma once

#include <random>
#include <string>

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>
#include <torch/serialize/input-archive.h>
#include <torch/serialize/output-archive.h>

namespace utopia::algos {

void write_string(torch::serialize::OutputArchive& archive, const std::string& key,
                  const std::string& value);
std::string read_string(torch::serialize::InputArchive& archive, const std::string& key);

void write_rng(torch::serialize::OutputArchive& archive, const std::string& key,
               const std::mt19937_64& rng);
void read_rng(torch::serialize::InputArchive& archive, const std::string& key,
              std::mt19937_64& rng);

// A module's or an optimiser's state as a nested archive under `key`.
void write_module(torch::serialize::OutputArchive& archive, const std::string& key,
                  const torch::nn::Module& module);
// Throws std::runtime_error when a saved tensor's shape is not the built module's (a
// checkpoint of networks of another width).
void read_module(torch::serialize::InputArchive& archive, const std::string& key,
                 torch::nn::Module& module);
void write_optimizer(torch::serialize::OutputArchive& archive, const std::string& key,
                     const torch::optim::Optimizer& optimizer);
// The optimizer's state (Adam's moments and step counts) from the archive; its options
// (learning rate, betas, eps) stay the ones it was built with from the config, so a fork
// that changes them (`utopia fork --set`) takes effect. A resume loses nothing: every
// scheduled learning rate is set again before each update that uses it.
void read_optimizer(torch::serialize::InputArchive& archive, const std::string& key,
                    torch::optim::Optimizer& optimizer);

// dst <- tau * src + (1 - tau) * dst for every parameter (tau = 1: a hard copy).
void blend_parameters(const torch::nn::Module& src, torch::nn::Module& dst, double tau);

// All parameters of `module`, flattened in registration order, appended to `out`.
void append_parameters(const torch::nn::Module& module, std::vector<float>& out);

}  // namespace utopia::algos
