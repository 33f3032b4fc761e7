#include "headloc/core/stats.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "headloc/core/format.h"
#include "headloc/core/select.h"

namespace headloc {
namespace {

TEST(Stats, MedianOfOddAndEvenCounts) {
  EXPECT_DOUBLE_EQ(median(std::vector<double>{3, 1, 2}), 2.0);
  EXPECT_DOUBLE_EQ(median(std::vector<double>{4, 1, 3, 2}), 2.5);
  EXPECT_DOUBLE_EQ(median(std::vector<double>{7}), 7.0);
  EXPECT_TRUE(std::isnan(median(std::vector<double>{})));
}

TEST(Stats, NearestRankPercentileIsAlwaysASample) {
  std::vector<double> v;
  for (int i = 1; i <= 100; ++i) v.push_back(i);  // 1..100
  EXPECT_DOUBLE_EQ(percentile(v, 0.99), 99.0);
  EXPECT_DOUBLE_EQ(percentile(v, 0.5), 50.0);
  EXPECT_DOUBLE_EQ(percentile(v, 0.0), 1.0);
  EXPECT_DOUBLE_EQ(percentile(v, 1.0), 100.0);
  EXPECT_DOUBLE_EQ(percentile(std::vector<double>{5, 1, 9}, 0.34), 5.0);  // ceil(1.02) = 2nd
}

TEST(Stats, LinearPercentileMatchesNumpyDefault) {
  const std::vector<double> v{1, 2, 3, 4};
  // numpy.percentile([1, 2, 3, 4], [10, 50, 90]) = [1.3, 2.5, 3.7]
  EXPECT_NEAR(percentile(v, 0.1, Percentile::kLinear), 1.3, 1e-12);
  EXPECT_NEAR(percentile(v, 0.5, Percentile::kLinear), 2.5, 1e-12);
  EXPECT_NEAR(percentile(v, 0.9, Percentile::kLinear), 3.7, 1e-12);
  EXPECT_DOUBLE_EQ(percentile(v, 1.0, Percentile::kLinear), 4.0);
}

TEST(Stats, PercentileRejectsQOutsideTheUnitInterval) {
  const std::vector<double> v{1, 2};
  EXPECT_THROW(percentile(v, -0.1), std::invalid_argument);
  EXPECT_THROW(percentile(v, 1.5), std::invalid_argument);
  EXPECT_THROW(percentile(v, std::nan("")), std::invalid_argument);
}

// kth_smallest against std::nth_element, the reference: the same value at every k of small
// samples and random k of large ones, with many ties, sorted and reversed input, and its
// postcondition (nothing larger before k, nothing smaller after).
TEST(Stats, KthSmallestIsTheValueNthElementGives) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 300; ++trial) {
    const std::size_t n = 1 + rng() % (trial < 200 ? 40 : 2000);
    const int levels = trial % 3 == 0 ? 4 : 1000000;  // heavy ties or nearly distinct
    std::vector<double> v(n);
    for (double& x : v) x = static_cast<double>(rng() % levels) * 0.37 - 3.0;
    if (trial % 7 == 1) std::sort(v.begin(), v.end());
    if (trial % 7 == 2) std::sort(v.rbegin(), v.rend());
    const std::size_t ks = n <= 40 ? n : 25;
    for (std::size_t t = 0; t < ks; ++t) {
      const std::size_t k = n <= 40 ? t : rng() % n;
      std::vector<double> expected = v, got = v;
      std::nth_element(expected.begin(), expected.begin() + static_cast<std::ptrdiff_t>(k),
                       expected.end());
      const double value = kth_smallest(got, k);
      ASSERT_EQ(value, expected[k]) << "n " << n << ", k " << k << ", trial " << trial;
      ASSERT_EQ(got[k], value);
      for (std::size_t i = 0; i < k; ++i) ASSERT_LE(got[i], value);
      for (std::size_t i = k + 1; i < n; ++i) ASSERT_GE(got[i], value);
      std::sort(got.begin(), got.end());
      std::sort(expected.begin(), expected.end());
      ASSERT_EQ(got, expected);  // a permutation of the input
    }
  }
  std::vector<double> one{1.0};
  EXPECT_THROW(kth_smallest(one, 1), std::invalid_argument);
}

TEST(Stats, SummaryOfASample) {
  const Summary s = summarize(std::vector<double>{2, 4, 6, 8});
  EXPECT_EQ(s.count, 4u);
  EXPECT_DOUBLE_EQ(s.min, 2);
  EXPECT_DOUBLE_EQ(s.max, 8);
  EXPECT_DOUBLE_EQ(s.mean, 5);
  EXPECT_DOUBLE_EQ(s.median, 5);
  EXPECT_DOUBLE_EQ(s.p99, 8);
  EXPECT_TRUE(std::isnan(summarize(std::vector<double>{}).median));
}

TEST(Format, FixedJsonAndPercent) {
  EXPECT_EQ(fixed(1.5, 2), "1.50");
  EXPECT_EQ(fixed(std::nan(""), 2), "nan");
  EXPECT_EQ(json_number(2.0 / 3.0), "0.667");
  EXPECT_EQ(json_number(INFINITY), "null");
  EXPECT_EQ(percent(0.1234), "12.3%");
  EXPECT_EQ(duration_text(0.0125), "12.5 ms");
  EXPECT_EQ(duration_text(1.5), "1.500 s");
  EXPECT_DOUBLE_EQ(round_to(1.23456, 2), 1.23);
  EXPECT_EQ(significant(0.25), "0.25");
  EXPECT_EQ(significant(1234.5, 3), "1.23e+03");
  EXPECT_EQ(significant(12.3456, 3), "12.3");
}

}  // namespace
}  // namespace headloc
