#pragma once

#include <cstdint>

namespace foresight::common {

// The increment of the splitmix64 generator: 2^64 divided by the golden ratio, odd.
inline constexpr uint64_t kSplitMix64Increment = 0x9E3779B97F4A7C15ull;

// One step of the splitmix64 generator (Steele, Lea and Flood, 2014): x advanced by the
// increment, then mixed. A bijection of the 64-bit integers whose consecutive outputs are
// statistically independent; seeds derived from (base, index) pairs through it do not correlate.
[[nodiscard]] constexpr uint64_t SplitMix64(uint64_t x) {
  x += kSplitMix64Increment;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

}  // namespace foresight::common
