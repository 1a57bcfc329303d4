// Draws for a batch split over processes (modules::BatchNoise): each part gets the rows
// of the whole batch's draw, and the generators stay in step.
#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "modules/batch_noise.h"

using utopia::modules::BatchNoise;
using utopia::modules::pick_rows;
using utopia::modules::RowLayout;

namespace {
at::Generator generator() { return at::make_generator<at::CPUGeneratorImpl>(3); }
}  // namespace

TEST_CASE("a split batch's rows get the whole batch's noise", "[modules][distributed]") {
  auto g_whole = generator(), g0 = generator(), g1 = generator();
  const auto whole = BatchNoise(g_whole).randn({10, 4});
  const auto part0 = BatchNoise(g0, RowLayout::span(0, 6, 10)).randn({6, 4});
  const auto part1 = BatchNoise(g1, RowLayout::span(6, 4, 10)).randn({4, 4});
  CHECK(torch::equal(part0, whole.slice(0, 0, 6)));
  CHECK(torch::equal(part1, whole.slice(0, 6, 10)));
  // The generators have drawn the same numbers: the next draws agree too.
  const auto next = torch::rand({3}, g_whole);
  CHECK(torch::equal(torch::rand({3}, g0), next));
  CHECK(torch::equal(torch::rand({3}, g1), next));
  // Rows along another dimension, and integers.
  auto g2 = generator(), g3 = generator();
  const auto columns = BatchNoise(g2).rand({3, 10});
  CHECK(torch::equal(BatchNoise(g3, RowLayout::span(2, 5, 10)).rand({3, 5}, 1),
                     columns.slice(1, 2, 7)));
  auto g4 = generator(), g5 = generator();
  const auto ints = BatchNoise(g4).randint(1, 21, {8});
  CHECK(torch::equal(BatchNoise(g5, RowLayout::span(5, 3, 8)).randint(1, 21, {3}),
                     ints.slice(0, 5, 8)));
  // A draw whose row count is not this process's is a bug, not a silent mismatch.
  auto g6 = generator();
  CHECK_THROWS_AS(BatchNoise(g6, RowLayout::span(0, 6, 10)).randn({5, 4}), std::logic_error);
}

TEST_CASE("rows of agents, and picks among all processes' rows", "[modules][distributed]") {
  RowLayout l;
  l.global_rows = 4;
  l.rows = torch::tensor({1, 3}, torch::kInt64);
  const RowLayout agents = l.per_row(2);  // rows 1 and 3 of 4 as agent rows of 8
  CHECK(agents.global_rows == 8);
  CHECK(torch::equal(agents.rows, torch::tensor({2, 3, 6, 7}, torch::kInt64)));
  // This process holds global rows 2..4 of 6; the picks 5, 3, 2, 3, 0 include its rows
  // 3, 2 and 3 (local 1, 0, 1), at positions 1, 2, 3 of the 5 picks.
  const auto picked =
      pick_rows(torch::tensor({5, 3, 2, 3, 0}, torch::kInt64), RowLayout::span(2, 3, 6));
  CHECK(torch::equal(picked.local, torch::tensor({1, 0, 1}, torch::kInt64)));
  CHECK(picked.layout.global_rows == 5);
  CHECK(torch::equal(picked.layout.rows, torch::tensor({1, 2, 3}, torch::kInt64)));
  // One process: the picks are its rows as they are.
  const auto all = pick_rows(torch::tensor({4, 1}, torch::kInt64), RowLayout{});
  CHECK(all.layout.whole());
  CHECK(torch::equal(all.local, torch::tensor({4, 1}, torch::kInt64)));
}

TEST_CASE("no noise: zeros for normal draws, an error for the others", "[modules]") {
  const BatchNoise none = BatchNoise::none();
  REQUIRE(none.is_none());
  REQUIRE(torch::equal(none.randn({3, 2}), torch::zeros({3, 2})));
  REQUIRE(none.per_row(4).is_none());
  CHECK_THROWS_AS(none.rand({3}), std::logic_error);
  CHECK_THROWS_AS(none.randint(0, 5, {3}), std::logic_error);
  auto g = generator();
  REQUIRE_FALSE(BatchNoise(g).is_none());
}
