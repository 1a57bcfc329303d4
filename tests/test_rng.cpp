#include <algorithm>
#include <cmath>

#include <catch2/catch.hpp>

#include "utopia/core/rng.h"

namespace utopia {

TEST_CASE("SplitMix64Stream gives the reference SplitMix64 sequence", "[rng]") {
  // Vigna's splitmix64.c from state 0.
  SplitMix64Stream stream(0);
  CHECK(stream() == 0xe220a8397b1dcdafull);
  CHECK(stream() == 0x6e789e6aa1b965f4ull);
  CHECK(stream() == 0x06c45d188009454full);
  stream.seed(0);  // reseeding restarts the sequence
  CHECK(stream() == 0xe220a8397b1dcdafull);
}

TEST_CASE("SplitMix64Stream::uniform maps the top 24 bits onto lo up to hi", "[rng]") {
  // 0xe220a8... >> 40 = 0xe220a8 = 14819496; / 2^24 = 0.883298...; -1 + 3 * that.
  SplitMix64Stream stream(0);
  CHECK(stream.uniform(-1.0f, 2.0f) == Approx(-1.0 + 3.0 * 14819496.0 / 16777216.0).epsilon(1e-7));
  float lowest = 1, highest = -1;
  double sum = 0;
  for (int k = 0; k < 100000; ++k) {
    float u = stream.uniform(-1.0f, 1.0f);
    lowest = std::min(lowest, u), highest = std::max(highest, u), sum += u;
  }
  CHECK(lowest >= -1.0f);
  CHECK(highest < 1.0f);
  CHECK(std::abs(sum / 100000) < 0.01);  // mean 0 within ~5 standard errors
}

}  // namespace utopia
