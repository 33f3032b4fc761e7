// Rectification (stereo-color-face-localization.txt, II.A step 2): remaps a raw pair so that
// epipolar lines become image rows. The maps are built once from the rig (K, D, R1, R2, P1, P2)
// and applied per frame with bilinear interpolation.
#pragma once

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

class Rectifier {
 public:
  explicit Rectifier(const Rig& rig);

  // Rectifies a raw pair of the rig's image size (8-bit grey or BGR). Output buffers are reused
  // between calls. Throws Error on a size mismatch.
  void rectify(const cv::Mat& left_raw, const cv::Mat& right_raw, cv::Mat& left_rect,
               cv::Mat& right_rect) const;

  const Rig& rig() const { return rig_; }

 private:
  Rig rig_;
  cv::Mat map_left_x_, map_left_y_, map_right_x_, map_right_y_;  // fixed-point maps (CV_16SC2)
};

}  // namespace headloc
