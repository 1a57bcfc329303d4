// TD(lambda) targets against hand-computed arrays (gamma 0.9, lambda 0.5 and 0).
#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "utopia/algos/value_based/td_lambda.h"

using utopia::algos::td_lambda_targets;

namespace {
void require_close(const torch::Tensor& got, const std::vector<std::vector<float>>& expected) {
  REQUIRE(got.size(0) == static_cast<int64_t>(expected.size()));
  for (size_t b = 0; b < expected.size(); ++b)
    for (size_t t = 0; t < expected[b].size(); ++t)
      REQUIRE(got[static_cast<int64_t>(b)][static_cast<int64_t>(t)].item<float>() ==
              Approx(expected[b][t]).margin(1e-5));
}
}  // namespace

TEST_CASE("TD(lambda) targets match hand-worked episodes", "[algos][td_lambda]") {
  // Episode 0 terminates at its last step; episode 1 is cut by the time limit (bootstraps);
  // episode 2 terminates after 2 steps and is padded.
  auto rewards = torch::tensor({{1.0f, 2.0f, 3.0f}, {1.0f, 1.0f, 1.0f}, {1.0f, 1.0f, 0.0f}});
  auto terminated = torch::tensor({{0.0f, 0.0f, 1.0f}, {0.0f, 0.0f, 0.0f}, {0.0f, 1.0f, 0.0f}});
  auto filled = torch::tensor({{1.0f, 1.0f, 1.0f}, {1.0f, 1.0f, 1.0f}, {1.0f, 1.0f, 0.0f}});
  auto target_qs = torch::tensor(
      {{10.0f, 20.0f, 30.0f, 40.0f}, {1.0f, 2.0f, 3.0f, 4.0f}, {5.0f, 6.0f, 7.0f, 8.0f}});
  // G_2 = 3; G_1 = .45*3 + 2 + .45*30 = 16.85; G_0 = .45*16.85 + 1 + .45*20 = 17.5825
  // G_3 = 4; G_2 = .45*4 + 1 + .45*4 = 4.6; G_1 = .45*4.6 + 1 + .45*3 = 4.42; G_0 = 3.889
  // G_1 = 1; G_0 = .45*1 + 1 + .45*6 = 4.15; the padded step is 0.
  require_close(td_lambda_targets(rewards, terminated, filled, target_qs, 0.9, 0.5),
                {{17.5825f, 16.85f, 3.0f}, {3.889f, 4.42f, 4.6f}, {4.15f, 1.0f, 0.0f}});
  // lambda = 0: one-step targets r + gamma Qbar' (1 - term).
  require_close(td_lambda_targets(rewards, terminated, filled, target_qs, 0.9, 0.0),
                {{19.0f, 29.0f, 3.0f}, {2.8f, 3.7f, 4.6f}, {6.4f, 1.0f, 0.0f}});
}

TEST_CASE("TD(lambda) targets broadcast over a trailing agent axis (IQL)", "[algos][td_lambda]") {
  auto rewards = torch::tensor({{1.0f, 2.0f, 3.0f}}).unsqueeze(-1);
  auto terminated = torch::tensor({{0.0f, 0.0f, 1.0f}}).unsqueeze(-1);
  auto filled = torch::ones({1, 3, 1});
  auto per_agent = torch::stack({torch::tensor({10.0f, 20.0f, 30.0f, 40.0f}),
                                 torch::tensor({0.0f, 0.0f, 0.0f, 0.0f})},
                                -1)
                       .unsqueeze(0);
  auto g = td_lambda_targets(rewards, terminated, filled, per_agent, 0.9, 0.5);
  REQUIRE(g.sizes() == torch::IntArrayRef({1, 3, 2}));
  REQUIRE(g[0][0][0].item<float>() == Approx(17.5825f));
  // Agent 1 sees zero values: G_2 = 3, G_1 = .45*3 + 2 = 3.35, G_0 = .45*3.35 + 1 = 2.5075
  REQUIRE(g[0][0][1].item<float>() == Approx(2.5075f));
}
