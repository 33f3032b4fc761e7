// Rectification (stereo-color-face-localization.txt, II.A step 2): remaps a raw pair so that
// epipolar lines become image rows. The maps are built once from the rig (K, D, R1, R2, P1, P2)
// and applied per frame with bilinear interpolation.
#pragma once

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"

namespace headloc {

class Rectifier {
 public:
  // remap_identity false (the default): when both fixed-point maps are exactly the identity (every
  // pixel maps to itself with a zero fraction: a rig whose images arrive rectified, such as an
  // OAK-D's streams, an imported replay or a rendered cell), the images are copied instead of
  // remapped. cv::remap with such maps returns its input unchanged, so the outputs are the same
  // bytes (tests/stereo/rectifier_test.cc compares both paths); true always remaps (the reference).
  explicit Rectifier(const Rig& rig, bool remap_identity = false);

  // True when the maps are the identity and the images are copied, not remapped.
  bool passes_through() const { return pass_through_; }

  // Rectifies a raw pair of the rig's image size (8-bit grey or BGR). Output buffers are reused
  // between calls. Throws Error on a size mismatch.
  void rectify(const cv::Mat& left_raw, const cv::Mat& right_raw, cv::Mat& left_rect,
               cv::Mat& right_rect) const;

  // What the locate pipeline needs, with a third of the remapping: the left image in colour
  // (skin) and grey (cvtColor of the rectified colour image, as rectify() and then the disparity
  // engine's conversion give it) and the right image in grey only, converted before it is remapped
  // (one channel instead of three). The right grey can differ from cvtColor of rectify()'s right
  // image by the rounding of the two steps taken in the other order: at most 2 grey levels
  // (tests/stereo/rectifier_test.cc measures it); with the identity maps of an already rectified
  // rig it is the same. left_raw, right_raw: 8-bit BGR (or grey: left_colour is then grey too).
  // Throws Error on a size mismatch.
  void rectify_colour_and_grey(const cv::Mat& left_raw, const cv::Mat& right_raw,
                               cv::Mat& left_colour, cv::Mat& left_grey, cv::Mat& right_grey);

  const Rig& rig() const { return rig_; }

 private:
  Rig rig_;
  // Fixed-point maps, built once: CV_16SC2 integer positions and CV_16UC1 interpolation indices.
  cv::Mat map_left_x_, map_left_y_, map_right_x_, map_right_y_;
  cv::Mat right_raw_grey_;  // rectify_colour_and_grey's buffer
  bool pass_through_ = false;
};

}  // namespace headloc
