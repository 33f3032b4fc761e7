// Pictures of disparity maps for people: colour-mapped, invalid pixels black.
#pragma once

#include <opencv2/core.hpp>

namespace headloc {

// Maps disparity 0..max_disparity_px to a colour scale (near = warm), +inf or NaN to black.
// Returns CV_8UC3 BGR.
cv::Mat colorize_disparity(const cv::Mat& disparity, float max_disparity_px);

}  // namespace headloc
