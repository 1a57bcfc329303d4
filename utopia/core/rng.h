// Seeding rules. One rule everywhere: a child seed is a hash of its parent seed and
// the child's coordinates (env index, episode index, stream name), so any stream can
// be recreated from the run seed alone.
#pragma once

#include <cstdint>
#include <string_view>

namespace utopia {

// SplitMix64 finaliser: a bijective 64-bit mix with good avalanche.
constexpr uint64_t splitmix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

constexpr uint64_t derive_seed(uint64_t parent, uint64_t a) {
  return splitmix64(parent ^ splitmix64(a));
}

constexpr uint64_t derive_seed(uint64_t parent, uint64_t a, uint64_t b) {
  return derive_seed(derive_seed(parent, a), b);
}

// A small, fast random stream for simulators: the SplitMix64 sequence (a Weyl counter
// through the finaliser above). Eight bytes of state, so seeding per episode is free
// (std::mt19937_64 fills 2.5 KB on every seed), and its float draws are defined here
// rather than by the standard library, so they are the same under any toolchain.
class SplitMix64Stream {
 public:
  using result_type = uint64_t;
  explicit SplitMix64Stream(uint64_t seed = 0) : state_(seed) {}
  void seed(uint64_t seed) { state_ = seed; }
  static constexpr uint64_t min() { return 0; }
  static constexpr uint64_t max() { return ~uint64_t{0}; }
  uint64_t operator()() {
    const uint64_t x = state_;
    state_ += 0x9E3779B97F4A7C15ull;  // splitmix64 adds the same step before mixing
    return splitmix64(x);
  }
  // Uniform over [lo, hi) from the top 24 bits (a float's whole mantissa); the final
  // rounding can give hi itself for some ranges.
  float uniform(float lo, float hi) {
    const float unit = static_cast<float>((*this)() >> 40) * (1.0f / 16777216.0f);
    return lo + (hi - lo) * unit;
  }

 private:
  uint64_t state_;
};

// FNV-1a of a stream name, so streams can be named ("eval", "replay", ...).
constexpr uint64_t stream_id(std::string_view name) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (char c : name) h = (h ^ static_cast<unsigned char>(c)) * 0x100000001b3ull;
  return h;
}

}  // namespace utopia
