// This machine's matrix-multiply rate at the shapes the model-based learners use, beside a
// large square GEMM: how far the world-model and PPO updates are from the CPU's peak.
//   ./build/utopia_gemm_rate            (one thread, as runs use)
#include <chrono>
#include <cstdio>
#include <vector>

#include <torch/torch.h>

#include "utopia/runner/compute_info.h"

namespace {

// Multiply-add FLOPs per second of y = x w over `repeats` calls, forward only.
double gflops(int64_t rows, int64_t in, int64_t out, int repeats) {
  auto x = torch::randn({rows, in}), w = torch::randn({in, out});
  auto y = torch::mm(x, w);  // warm-up
  const auto start = std::chrono::steady_clock::now();
  for (int i = 0; i < repeats; ++i) y = torch::mm(x, w);
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return 2.0 * static_cast<double>(rows * in * out) * repeats / seconds / 1e9;
}

}  // namespace

int main() {
  torch::set_num_threads(1);
  struct Shape {
    const char* what;
    int64_t rows, in, out;
    int repeats;
  };
  const std::vector<Shape> shapes = {
      {"square 1024 (reference)", 1024, 1024, 1024, 20},
      {"RSSM step, 16 sequences: [16 x 384] x [384 x 128]", 16, 384, 128, 20000},
      {"RSSM step, 40 sequences: [40 x 384] x [384 x 128]", 40, 384, 128, 20000},
      {"heads over a whole batch, 16 x 61 steps: [976 x 384] x [384 x 128]", 976, 384, 128, 500},
      {"heads over chunks, 40 x 21 steps: [840 x 384] x [384 x 128]", 840, 384, 128, 500},
      {"imagination step, 128 starts x 3 agents: [384 x 128] x [128 x 128]", 384, 128, 128, 5000},
      {"PPO actor, 128 x 25 x 3 rows: [9600 x 128] x [128 x 128]", 9600, 128, 128, 100},
  };
  std::printf("%s\n", utopia::runner::describe_compute().c_str());
  std::printf("%-70s %10s\n", "matrix multiply (one thread)", "GFLOP/s");
  for (const auto& s : shapes)
    std::printf("%-70s %10.1f\n", s.what, gflops(s.rows, s.in, s.out, s.repeats));
  return 0;
}
