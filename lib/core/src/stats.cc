#include "headloc/core/stats.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include "headloc/core/select.h"

namespace headloc {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}

namespace {

// Moves the elements that are `before` the pivot (x < pivot, or x <= pivot) to the front and
// returns their count. Branch-free Lomuto: [i, j) stays not-before.
template <class Before>
std::size_t partition_by(double* a, std::size_t n, Before before) {
  std::size_t i = 0;
  for (std::size_t j = 0; j < n; ++j) {
    const double x = a[j];
    a[j] = a[i];
    a[i] = x;
    i += before(x) ? 1 : 0;
  }
  return i;
}

}  // namespace

double kth_smallest(std::span<double> values, std::size_t k) {
  if (k >= values.size()) throw std::invalid_argument("kth_smallest: k must be below the size");
  double* a = values.data();
  std::size_t n = values.size();
  constexpr std::size_t kSmall = 16;
  while (n > kSmall) {
    const double x = a[0], y = a[n / 2], z = a[n - 1];
    const double pivot = std::max(std::min(x, y), std::min(std::max(x, y), z));  // median of 3
    const std::size_t less = partition_by(a, n, [pivot](double v) { return v < pivot; });
    if (k < less) {
      n = less;
      continue;
    }
    const std::size_t equal =
        partition_by(a + less, n - less, [pivot](double v) { return v <= pivot; });
    if (equal == 0) {  // a NaN pivot: nothing compares
      std::nth_element(a, a + k, a + n);
      return a[k];
    }
    if (k < less + equal) return a[k];  // == pivot
    a += less + equal;
    k -= less + equal;
    n -= less + equal;
  }
  std::sort(a, a + n);
  return a[k];
}

double median(std::span<const double> values) {
  if (values.empty()) return kNaN;
  std::vector<double> v(values.begin(), values.end());
  const std::size_t mid = v.size() / 2;
  const double upper = kth_smallest(v, mid);
  if (v.size() % 2 == 1) return upper;
  const double lower = *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid));
  return 0.5 * (lower + upper);
}

double percentile(std::span<const double> values, double q, Percentile method) {
  if (!(q >= 0.0 && q <= 1.0)) throw std::invalid_argument("percentile: q must be in [0, 1]");
  if (values.empty()) return kNaN;
  std::vector<double> v(values.begin(), values.end());
  const double n = static_cast<double>(v.size());
  if (method == Percentile::kNearestRank) {
    const double rank = std::max(1.0, std::ceil(q * n));
    const auto k = static_cast<std::ptrdiff_t>(std::min(rank, n) - 1);
    return kth_smallest(v, static_cast<std::size_t>(k));
  }
  std::sort(v.begin(), v.end());
  const double h = q * (n - 1);
  const auto lo = static_cast<std::size_t>(std::floor(h));
  if (lo + 1 >= v.size()) return v.back();
  return v[lo] + (h - static_cast<double>(lo)) * (v[lo + 1] - v[lo]);
}

Summary summarize(std::span<const double> values) {
  Summary s;
  s.count = values.size();
  if (values.empty()) {
    s.min = s.median = s.mean = s.p99 = s.max = kNaN;
    return s;
  }
  const auto [lo, hi] = std::minmax_element(values.begin(), values.end());
  s.min = *lo;
  s.max = *hi;
  s.mean = std::accumulate(values.begin(), values.end(), 0.0) / static_cast<double>(values.size());
  s.median = median(values);
  s.p99 = percentile(values, 0.99);
  return s;
}

}  // namespace headloc
