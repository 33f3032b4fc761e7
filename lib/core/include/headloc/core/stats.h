// The one median and percentile of headloc. Every report (calibration, head evaluation, monitor
// metrics, the programs' timings) uses these, so the same word means the same number everywhere.
//
// Definitions (for n sorted values v[0] <= ... <= v[n-1]):
//  - median(): the middle value for odd n, the mean of the two middle values for even n.
//  - percentile(v, q, Percentile::kNearestRank): the smallest value with at least q*n values at or
//    below it, v[ceil(q*n) - 1] (v[0] for q = 0). Always one of the samples: use it for latency
//    ("p99 = 12 ms" means 99% of frames took at most 12 ms).
//  - percentile(v, q, Percentile::kLinear): linear interpolation between closest ranks,
//    v[floor(h)] + (h - floor(h)) * (v[floor(h)+1] - v[floor(h)]) with h = q*(n-1) (NumPy's and
//    R type 7's default). Use it for accuracy spreads of small samples.
// Empty input returns NaN (there is no such number; reports print "null"). q outside [0, 1]
// throws std::invalid_argument. NaN inputs are the caller's to filter.
#pragma once

#include <span>
#include <vector>

namespace headloc {

enum class Percentile { kNearestRank, kLinear };

double median(std::span<const double> values);
double percentile(std::span<const double> values, double q,
                  Percentile method = Percentile::kNearestRank);

// Summary of a sample, as reports print it.
struct Summary {
  std::size_t count = 0;
  double min = 0, median = 0, mean = 0, p99 = 0, max = 0;  // NaN when count == 0
};
Summary summarize(std::span<const double> values);

}  // namespace headloc
