#include "headloc/stereo/rectifier.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/image_io.h"

namespace headloc {
namespace {

// True when a CV_16SC2 + CV_16UC1 map sends every pixel (x, y) to itself with no fraction.
bool is_identity_map(const cv::Mat& xy, const cv::Mat& fraction) {
  if (cv::countNonZero(fraction) != 0) return false;
  for (int y = 0; y < xy.rows; ++y) {
    const cv::Vec2s* row = xy.ptr<cv::Vec2s>(y);
    for (int x = 0; x < xy.cols; ++x)
      if (row[x][0] != x || row[x][1] != y) return false;
  }
  return true;
}

void to_grey(const cv::Mat& in, cv::Mat& out) {
  cv::cvtColor(in, out, in.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
}

}  // namespace

Rectifier::Rectifier(const Rig& rig, bool remap_identity) : rig_(rig) {
  rig_.validate();
  cv::initUndistortRectifyMap(cv::Mat(rig_.K1), rig_.D1, cv::Mat(rig_.R1), cv::Mat(rig_.P1),
                              rig_.image_size, CV_16SC2, map_left_x_, map_left_y_);
  cv::initUndistortRectifyMap(cv::Mat(rig_.K2), rig_.D2, cv::Mat(rig_.R2), cv::Mat(rig_.P2),
                              rig_.image_size, CV_16SC2, map_right_x_, map_right_y_);
  pass_through_ = !remap_identity && is_identity_map(map_left_x_, map_left_y_) &&
                  is_identity_map(map_right_x_, map_right_y_);
}

void Rectifier::rectify(const cv::Mat& left_raw, const cv::Mat& right_raw, cv::Mat& left_rect,
                        cv::Mat& right_rect) const {
  require_same_shape(left_raw, right_raw, "rectify");
  require_image_size(rig_, left_raw.size(), "the left image");
  if (pass_through_) {
    left_raw.copyTo(left_rect);
    right_raw.copyTo(right_rect);
    return;
  }
  cv::remap(left_raw, left_rect, map_left_x_, map_left_y_, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  cv::remap(right_raw, right_rect, map_right_x_, map_right_y_, cv::INTER_LINEAR,
            cv::BORDER_CONSTANT);
}

void Rectifier::rectify_colour_and_grey(const cv::Mat& left_raw, const cv::Mat& right_raw,
                                        cv::Mat& left_colour, cv::Mat& left_grey,
                                        cv::Mat& right_grey) {
  require_same_shape(left_raw, right_raw, "rectify");
  require_image_size(rig_, left_raw.size(), "the left image");
  if (pass_through_) {
    left_raw.copyTo(left_colour);
    if (left_colour.channels() == 1) {
      left_grey = left_colour;
    } else {
      to_grey(left_colour, left_grey);
    }
    if (right_raw.channels() == 1) {
      right_raw.copyTo(right_grey);
    } else {
      to_grey(right_raw, right_grey);
    }
    return;
  }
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
