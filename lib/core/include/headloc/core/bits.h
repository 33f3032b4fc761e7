// Bit counting without the popcnt instruction, which the x86-64 baseline this project compiles
// for lacks: there std::popcount becomes a call into libgcc (0.5% of the monitor frame's time
// in the profile, from the rig check's descriptor distances). tests/core/bits_test.cc compares
// popcount64 with std::popcount.
#pragma once

#include <cstdint>

namespace headloc {

// The number of bits set in x (the classic SWAR sum: pairs, nibbles, bytes, then one multiply).
constexpr int popcount64(std::uint64_t x) {
  x = x - ((x >> 1) & 0x5555555555555555ULL);
  x = (x & 0x3333333333333333ULL) + ((x >> 2) & 0x3333333333333333ULL);
  x = (x + (x >> 4)) & 0x0f0f0f0f0f0f0f0fULL;
  return static_cast<int>((x * 0x0101010101010101ULL) >> 56);
}

}  // namespace headloc
