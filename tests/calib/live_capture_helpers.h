// Helpers of the live capture tests: recorded pairs replayed as a camera would deliver them.
#pragma once

#include <string>
#include <utility>
#include <vector>

#include "headloc/calib/live_capture.h"
#include "headloc/core/image_io.h"

namespace headloc::calib_test {

constexpr int kStillFrames = 2;
constexpr int kRepeats = kStillFrames + 2;  // frames per pose: first sighting + still frames + 1

// Each recorded pair repeated kRepeats times, as a camera sees a board held still.
inline PairGrabber replay(const std::vector<std::pair<cv::Mat, cv::Mat>>& pairs, int repeats,
                          int* frames_given) {
  return [&pairs, repeats, frames_given](cv::Mat& l, cv::Mat& r) {
    const size_t i = static_cast<size_t>(*frames_given / repeats);
    if (i >= pairs.size()) return false;
    ++*frames_given;
    l = pairs[i].first;
    r = pairs[i].second;
    return true;
  };
}

inline LiveCaptureOptions options(int target_views) {
  LiveCaptureOptions o;
  o.board = parse_board("9x6", 0.02423);
  o.capture.still_frames = kStillFrames;
  o.capture.target_views = target_views;
  return o;
}

inline std::vector<std::pair<cv::Mat, cv::Mat>> sourishg(int first, int count) {
  std::vector<std::pair<cv::Mat, cv::Mat>> pairs;
  const std::string dir = std::string(HEADLOC_SOURCE_DIR) + "/data/calib/sourishg-set1/";
  for (int i = first; i < first + count; ++i)
    pairs.emplace_back(load_image(dir + "left" + std::to_string(i) + ".jpg"),
                       load_image(dir + "right" + std::to_string(i) + ".jpg"));
  return pairs;
}

}  // namespace headloc::calib_test
