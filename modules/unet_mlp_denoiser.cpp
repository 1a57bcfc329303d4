#include "modules/unet_mlp_denoiser.h"

#include <cmath>
#include <stdexcept>

#include <torch/torch.h>

namespace utopia::modules {

FilmResBlockImpl::FilmResBlockImpl(int64_t in, int64_t out, int64_t condition_dim) {
  norm1_ = register_module("norm1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({in})));
  fc1_ = register_module("fc1", torch::nn::Linear(in, out));
  film_ = register_module("film", torch::nn::Linear(condition_dim, 2 * out));
  norm2_ = register_module("norm2", torch::nn::LayerNorm(torch::nn::LayerNormOptions({out})));
  fc2_ = register_module("fc2", torch::nn::Linear(out, out));
  if (in != out) skip_ = register_module("skip", torch::nn::Linear(in, out));
  torch::NoGradGuard no_grad;  // start as the identity map plus skip
  fc2_->weight.zero_();
  fc2_->bias.zero_();
}

torch::Tensor FilmResBlockImpl::forward(const torch::Tensor& x, const torch::Tensor& condition) {
  auto h = fc1_->forward(torch::silu(norm1_->forward(x)));
  auto film = film_->forward(condition).chunk(2, 1);
  h = h * (1 + film[0]) + film[1];
  h = fc2_->forward(torch::silu(norm2_->forward(h)));
  return h + (skip_ ? skip_->forward(x) : x);
}

torch::Tensor sinusoidal_embedding(const torch::Tensor& steps, const torch::Tensor& frequencies) {
  auto angles = steps.to(torch::kFloat32).unsqueeze(1) * frequencies.unsqueeze(0);
  return torch::cat({angles.sin(), angles.cos()}, 1);
}

UNetMlpDenoiserImpl::UNetMlpDenoiserImpl(UNetMlpOptions o) : options_(o) {
  if (o.widths.empty()) throw std::invalid_argument("UNetMlp needs at least one width");
  const int64_t half = o.time_embedding / 2;
  std::vector<float> f(static_cast<size_t>(half));
  for (int64_t i = 0; i < half; ++i)  // periods from 1 to ~1000 steps
    f[static_cast<size_t>(i)] =
        static_cast<float>(std::exp(-std::log(1000.0) * static_cast<double>(i) /
                                    static_cast<double>(std::max<int64_t>(1, half - 1))));
  frequencies_ = register_buffer("frequencies", torch::tensor(f));
  time1_ = register_module("time1", torch::nn::Linear(2 * half + o.context_dim, o.condition_dim));
  time2_ = register_module("time2", torch::nn::Linear(o.condition_dim, o.condition_dim));
  in_ = register_module("input", torch::nn::Linear(o.data_dim, o.widths[0]));
  for (size_t i = 0; i < o.widths.size(); ++i) {
    const int64_t from = o.widths[i], to = o.widths[i + 1 < o.widths.size() ? i + 1 : i];
    down_.push_back(
        register_module("down" + std::to_string(i), FilmResBlock(from, to, o.condition_dim)));
  }
  const int64_t narrow = o.widths.back();
  middle_ = register_module("middle", FilmResBlock(narrow, narrow, o.condition_dim));
  for (size_t i = o.widths.size(); i-- > 0;) {
    const int64_t skip = o.widths[i + 1 < o.widths.size() ? i + 1 : i];
    const int64_t from = i + 1 < o.widths.size() ? o.widths[i + 1] : narrow;
    up_.push_back(register_module("up" + std::to_string(i),
                                  FilmResBlock(from + skip, o.widths[i], o.condition_dim)));
  }
  out_ = register_module("out", torch::nn::Linear(o.widths[0], o.data_dim));
}

torch::Tensor UNetMlpDenoiserImpl::forward(const torch::Tensor& x, const torch::Tensor& d,
                                           const torch::Tensor& context) {
  auto t = sinusoidal_embedding(d, frequencies_);
  if (options_.context_dim > 0) t = torch::cat({t, context}, 1);
  auto condition = time2_->forward(torch::silu(time1_->forward(t)));
  auto h = in_->forward(x);
  std::vector<torch::Tensor> skips;
  for (auto& block : down_) {
    h = block->forward(h, condition);
    skips.push_back(h);
  }
  h = middle_->forward(h, condition);
  for (auto& block : up_) {
    h = block->forward(torch::cat({h, skips.back()}, 1), condition);
    skips.pop_back();
  }
  return out_->forward(torch::silu(h));
}

}  // namespace utopia::modules
