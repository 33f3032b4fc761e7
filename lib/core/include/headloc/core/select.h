// Selection of the k-th smallest value (lib/core/src/stats.cc, beside median() and percentile(),
// which use it).
#pragma once

#include <cstddef>
#include <span>

namespace headloc {

// The k-th smallest of values (0-based, k < size; else std::invalid_argument), reordering them as
// std::nth_element does (values[k] is that element, none before it is larger, none after it
// smaller): the same value, found by quickselect with branch-free partitions, which on unordered
// data avoids most of std::nth_element's mispredicted branches (the median of the photometric
// fit's residuals runs ten times per head candidate). NaN inputs are the caller's to filter (with
// NaN it falls back to std::nth_element). tests/core/stats_test.cc compares it with
// std::nth_element.
double kth_smallest(std::span<double> values, std::size_t k);

}  // namespace headloc
