#include "headloc/core/bits.h"

#include <gtest/gtest.h>

#include <bit>
#include <cstdint>
#include <random>

namespace headloc {
namespace {

// Every single bit, all ones, zero, alternating patterns and random words of every density.
TEST(Bits, Popcount64IsStdPopcount) {
  EXPECT_EQ(popcount64(0), 0);
  EXPECT_EQ(popcount64(~std::uint64_t{0}), 64);
  EXPECT_EQ(popcount64(0x5555555555555555ULL), 32);
  EXPECT_EQ(popcount64(0xf0f0f0f0f0f0f0f0ULL), 32);
  for (int b = 0; b < 64; ++b) {
    EXPECT_EQ(popcount64(std::uint64_t{1} << b), 1) << b;
    EXPECT_EQ(popcount64(~(std::uint64_t{1} << b)), 63) << b;
  }
  std::mt19937_64 rng(9);
  for (int i = 0; i < 20000; ++i) {
    std::uint64_t x = rng();
    if (i % 3 == 1) x &= rng() & rng();  // sparse
    if (i % 3 == 2) x |= rng() | rng();  // dense
    ASSERT_EQ(popcount64(x), std::popcount(x)) << std::hex << x;
  }
  static_assert(popcount64(0xffULL) == 8);
}

}  // namespace
}  // namespace headloc
