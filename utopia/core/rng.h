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

// FNV-1a of a stream name, so streams can be named ("eval", "replay", ...).
constexpr uint64_t stream_id(std::string_view name) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (char c : name) h = (h ^ static_cast<unsigned char>(c)) * 0x100000001b3ull;
  return h;
}

}  // namespace utopia
