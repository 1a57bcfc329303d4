// WeightAverage: the moving average of parameters and the scope that computes with it.
#include <sstream>

#include <torch/torch.h>
#include <catch2/catch.hpp>

#include "utopia/algos/weight_average.h"

using utopia::algos::WeightAverage;

namespace {
torch::nn::Linear line(float w0, float w1, float b) {
  torch::nn::Linear lin(2, 1);
  torch::NoGradGuard no_grad;
  lin->weight.copy_(torch::tensor({{w0, w1}}));
  lin->bias.copy_(torch::tensor({b}));
  return lin;
}
float at_ones(torch::nn::Linear& lin) {
  torch::NoGradGuard no_grad;
  return lin->forward(torch::ones({1, 2})).item<float>();
}
void set(torch::nn::Linear& lin, float w0, float w1, float b) {
  torch::NoGradGuard no_grad;
  lin->weight.copy_(torch::tensor({{w0, w1}}));
  lin->bias.copy_(torch::tensor({b}));
}
}  // namespace

TEST_CASE("WeightAverage: the first update copies, later ones blend by the decay",
          "[algos][weight_average]") {
  auto lin = line(1, 2, 3);
  WeightAverage average({lin.get()});
  set(lin, 100, 100, 100);
  average.update(0.5);  // the first: a copy of (100, 100, 100), not a blend with (1, 2, 3)
  set(lin, 1, 2, 3);
  average.update(0.5);  // (50.5, 51, 51.5)
  set(lin, 3, 6, 7);
  average.update(0.75);  // 0.75 * (50.5, 51, 51.5) + 0.25 * (3, 6, 7) = (38.625, 39.75, 40.375)
  REQUIRE(average.updates() == 3);
  REQUIRE(at_ones(lin) == 16.0f);  // the live weights: 3 + 6 + 7
  const auto* weight_impl = lin->weight.unsafeGetTensorImpl();
  {
    WeightAverage::Scope scope(average);
    REQUIRE(at_ones(lin) == 118.75f);  // 38.625 + 39.75 + 40.375
    REQUIRE_THROWS_AS(average.update(0.5), std::logic_error);
    REQUIRE_THROWS_AS(WeightAverage::Scope(average), std::logic_error);
  }
  REQUIRE(at_ones(lin) == 16.0f);
  // The module's parameter is the same tensor (an optimiser holding it still updates it).
  REQUIRE(lin->weight.unsafeGetTensorImpl() == weight_impl);
  REQUIRE(lin->parameters()[0].unsafeGetTensorImpl() == weight_impl);
}

TEST_CASE("WeightAverage: saved and loaded; a missing one restarts from the parameters",
          "[algos][weight_average]") {
  auto lin = line(1, 2, 3);
  WeightAverage average({lin.get()});
  average.update(0.5);
  set(lin, 3, 4, 5);
  average.update(0.5);  // (2, 3, 4)
  std::stringstream bytes;
  {
    torch::serialize::OutputArchive archive;
    average.save(archive, "avg");
    archive.save_to(bytes);
  }
  auto other = line(5, 5, 5);
  WeightAverage loaded({other.get()});
  torch::serialize::InputArchive archive;
  archive.load_from(bytes);
  REQUIRE(loaded.load(archive, "avg"));
  REQUIRE(loaded.updates() == 2);
  {
    WeightAverage::Scope scope(loaded);
    REQUIRE(at_ones(other) == 9.0f);  // 2 + 3 + 4
  }
  REQUIRE(at_ones(other) == 15.0f);
  loaded.update(0.5);  // a blend, not a first copy: (3.5, 4, 4.5)
  {
    WeightAverage::Scope scope(loaded);
    REQUIRE(at_ones(other) == 12.0f);
  }

  // An archive without the key (a checkpoint of an earlier build).
  WeightAverage fresh({other.get()});
  fresh.update(0.5);
  set(other, 1, 1, 1);
  REQUIRE_FALSE(fresh.load(archive, "none"));
  REQUIRE(fresh.updates() == 0);
  {
    WeightAverage::Scope scope(fresh);
    REQUIRE(at_ones(other) == 3.0f);  // the parameters at the load
  }

  // A stored average of another shape is refused.
  torch::nn::Linear wider(3, 1);
  WeightAverage mismatched({wider.get()});
  REQUIRE_THROWS_WITH(mismatched.load(archive, "avg"), Catch::Contains("shape 1x2"));
}

TEST_CASE("WeightAverage: a scope over some of the modules swaps theirs only",
          "[algos][weight_average]") {
  auto first = line(1, 2, 3);
  auto second = line(10, 20, 30);
  WeightAverage average({first.get(), second.get()});
  average.update(0.5);  // copies: (1, 2, 3) and (10, 20, 30)
  set(first, 3, 4, 5);
  set(second, 30, 40, 50);
  {
    WeightAverage::Scope scope(average, {second.get()});
    REQUIRE(at_ones(first) == 12.0f);   // live: 3 + 4 + 5
    REQUIRE(at_ones(second) == 60.0f);  // the average: 10 + 20 + 30
    REQUIRE_THROWS_AS(WeightAverage::Scope(average), std::logic_error);
    REQUIRE_THROWS_AS(average.update(0.5), std::logic_error);
  }
  REQUIRE(at_ones(second) == 120.0f);  // live again
  average.update(0.5);                 // both blend: (2, 3, 4) and (20, 30, 40)
  {
    WeightAverage::Scope scope(average, {first.get()});
    REQUIRE(at_ones(first) == 9.0f);
    REQUIRE(at_ones(second) == 120.0f);
  }
  {
    WeightAverage::Scope scope(average);
    REQUIRE(at_ones(first) == 9.0f);
    REQUIRE(at_ones(second) == 90.0f);
  }
  // A module the average does not hold is refused, and leaves the live weights in place.
  auto stranger = line(0, 0, 0);
  REQUIRE_THROWS_WITH(WeightAverage::Scope(average, {stranger.get()}),
                      Catch::Contains("is not averaged"));
  REQUIRE(at_ones(first) == 12.0f);
  {
    WeightAverage::Scope after(average, {first.get(), second.get()});  // no scope left open
    REQUIRE(at_ones(second) == 90.0f);
  }
  // A module listed twice (or with a submodule of it) is swapped once, not swapped back.
  WeightAverage::Scope twice(average, {first.get(), first.get()});
  REQUIRE(at_ones(first) == 9.0f);
  REQUIRE(at_ones(second) == 120.0f);
}
