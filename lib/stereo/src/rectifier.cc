#include "headloc/stereo/rectifier.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/image_io.h"

namespace headloc {

Rectifier::Rectifier(const Rig& rig) : rig_(rig) {
  rig_.validate();
  cv::initUndistortRectifyMap(cv::Mat(rig_.K1), rig_.D1, cv::Mat(rig_.R1), cv::Mat(rig_.P1),
                              rig_.image_size, CV_16SC2, map_left_x_, map_left_y_);
  cv::initUndistortRectifyMap(cv::Mat(rig_.K2), rig_.D2, cv::Mat(rig_.R2), cv::Mat(rig_.P2),
                              rig_.image_size, CV_16SC2, map_right_x_, map_right_y_);
}

void Rectifier::rectify(const cv::Mat& left_raw, const cv::Mat& right_raw, cv::Mat& left_rect,
                        cv::Mat& right_rect) const {
  require_same_shape(left_raw, right_raw, "rectify");
  require_image_size(rig_, left_raw.size(), "the left image");
  cv::remap(left_raw, left_rect, map_left_x_, map_left_y_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  cv::remap(right_raw, right_rect, map_right_x_, map_right_y_, cv::INTER_LINEAR,
            cv::BORDER_CONSTANT);
}

void Rectifier::rectify_colour_and_grey(const cv::Mat& left_raw, const cv::Mat& right_raw,
                                        cv::Mat& left_colour, cv::Mat& left_grey,
                                        cv::Mat& right_grey) {
  require_same_shape(left_raw, right_raw, "rectify");
  require_image_size(rig_, left_raw.size(), "the left image");
  const auto to_grey = [](const cv::Mat& in, cv::Mat& out) {
    cv::cvtColor(in, out, in.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  };
  cv::remap(left_raw, left_colour, map_left_x_, map_left_y_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  if (left_colour.channels() == 1) {
    left_grey = left_colour;
  } else {
    to_grey(left_colour, left_grey);
  }
  if (right_raw.channels() != 1) to_grey(right_raw, right_raw_grey_);
  cv::remap(right_raw.channels() == 1 ? right_raw : right_raw_grey_, right_grey, map_right_x_,
            map_right_y_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
}

}  // namespace headloc
