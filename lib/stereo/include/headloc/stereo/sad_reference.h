// The plain reference of the SAD matcher: a direct transcription of eq. 6 with the same
// winner-take-all, left-right check, uniqueness and sub-pixel rules as the optimised engine, and no
// tricks. O(W H D B^2): for tests on small images only. The engine's measured map must equal it
// exactly.
#pragma once

#include <opencv2/core.hpp>

#include "headloc/stereo/disparity.h"

namespace headloc {

struct ReferenceSad {
  cv::Mat disparity;    // CV_32FC1, +inf where invalid (including the border without a full window)
  cv::Mat best_cost;    // CV_16UC1: the winner's SAD at every pixel with a full window, 0 elsewhere
  cv::Mat second_cost;  // CV_16UC1: the smallest SAD more than one step from the winner (65535 if
                        // none), at every pixel with a full window, 0 elsewhere
};

// left, right: CV_8UC1 rectified images; interest: CV_8UC1 mask (0 = reject) or empty.
ReferenceSad reference_sad(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                           const DisparityOptions& options);

// reference_sad(...).disparity.
cv::Mat reference_sad_disparity(const cv::Mat& left, const cv::Mat& right, const cv::Mat& interest,
                                const DisparityOptions& options);

}  // namespace headloc
