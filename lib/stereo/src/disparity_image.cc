#include "headloc/stereo/disparity_image.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace headloc {

cv::Mat colorize_disparity(const cv::Mat& disparity, float max_disparity_px) {
  CV_Assert(disparity.type() == CV_32FC1 && max_disparity_px > 0);
  cv::Mat scaled(disparity.size(), CV_8UC1);
  cv::Mat invalid(disparity.size(), CV_8UC1);
  for (int y = 0; y < disparity.rows; ++y) {
    const float* d = disparity.ptr<float>(y);
    uint8_t* s = scaled.ptr<uint8_t>(y);
    uint8_t* bad = invalid.ptr<uint8_t>(y);
    for (int x = 0; x < disparity.cols; ++x) {
      const bool ok = std::isfinite(d[x]);
      bad[x] = ok ? 0 : 255;
      s[x] = ok ? static_cast<uint8_t>(
                      std::lround(std::clamp(d[x] / max_disparity_px, 0.0f, 1.0f) * 255.0f))
                : 0;
    }
  }
  cv::Mat color;
  cv::applyColorMap(scaled, color, cv::COLORMAP_TURBO);
  color.setTo(cv::Scalar(0, 0, 0), invalid);
  return color;
}

}  // namespace headloc
