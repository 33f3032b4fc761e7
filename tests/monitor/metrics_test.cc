#include "headloc/monitor/metrics.h"

#include <limits>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace headloc {
namespace {

// The since-start histogram agrees with the exact nearest-rank statistics to one bin, in
// constant memory, however many frames are added.
TEST(LatencyHistogram, AgreesWithExactStatsToOneBin) {
  std::mt19937 rng(3);
  std::lognormal_distribution<double> latency(2.8, 0.3);  // ~16 ms with a long tail
  LatencyHistogram h;
  std::vector<double> all;
  for (int i = 0; i < 20000; ++i) {
    const double ms = latency(rng);
    h.add(ms);
    all.push_back(ms);
  }
  const LatencyStats exact = latency_stats(all);
  const LatencyStats binned = h.stats();
  EXPECT_EQ(h.count(), 20000u);
  EXPECT_DOUBLE_EQ(binned.max_ms, exact.max_ms);
  EXPECT_GE(binned.median_ms, exact.median_ms);
  EXPECT_LE(binned.median_ms, exact.median_ms + LatencyHistogram::kBinMs + 1e-9);
  EXPECT_GE(binned.p99_ms, exact.p99_ms);
  EXPECT_LE(binned.p99_ms, exact.p99_ms + LatencyHistogram::kBinMs + 1e-9);
}

TEST(LatencyHistogram, EmptyOutOfRangeAndBadValues) {
  LatencyHistogram h;
  EXPECT_DOUBLE_EQ(h.stats().median_ms, 0.0);
  EXPECT_DOUBLE_EQ(h.stats().max_ms, 0.0);
  h.add(5.0);
  EXPECT_NEAR(h.stats().median_ms, 5.0, LatencyHistogram::kBinMs + 1e-9);
  h.add(-3.0);  // a clock step backwards counts as 0
  h.add(std::numeric_limits<double>::quiet_NaN());
  h.add(1e6);  // beyond the last bin: counted there, the maximum stays exact
  EXPECT_EQ(h.count(), 4u);
  EXPECT_DOUBLE_EQ(h.stats().max_ms, 1e6);
  EXPECT_DOUBLE_EQ(h.stats().p99_ms, 1e6);  // a rank in the overflow bin is the maximum
}

}  // namespace
}  // namespace headloc
