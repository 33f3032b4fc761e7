// Refinement (c): filling the holes left by the interest operator and the left-right check.
//
// The seed fills a hole with the average depth of its neighbours. That is right inside a surface
// and wrong at an occlusion: the pixels beside a foreground object that the right camera cannot
// see belong to the background, and averaging pulls them halfway to the foreground. So each hole
// run along a row is filled from the valid pixels at its two ends:
//  - ends within smooth_gap_px of each other: linear interpolation (a surface; the seed's average),
//  - ends further apart: the smaller disparity, i.e. the farther, background side,
//  - one end only (image border): that end's value.
// Pixels still empty (rows without any measurement) are then filled the same way along columns.
// The result is dense whenever the input has at least one valid pixel.
#pragma once

#include <opencv2/core.hpp>

namespace headloc {

struct InterpolationOptions {
  float smooth_gap_px = 2.0f;  // ends closer than this are one surface; pixels, >= 0
};

// measured: CV_32FC1, +inf holes. filled: CV_32FC1 (may alias measured's buffer only if distinct
// Mats; it is (re)allocated as needed).
void fill_disparity_holes(const cv::Mat& measured, cv::Mat& filled,
                          const InterpolationOptions& options = {});

// The plain two-pass version (every row, then every column, each with the run rule above) that
// fill_disparity_holes must equal exactly (tests/stereo/disparity_test.cc).
void reference_fill_disparity_holes(const cv::Mat& measured, cv::Mat& filled,
                                    const InterpolationOptions& options = {});

}  // namespace headloc
