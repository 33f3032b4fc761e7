// The OpenCV peer the benchmarks compare against: StereoBM alone (64 disparities, block 9,
// OpenCV's defaults otherwise) on the rectified grey pair, rectified with OpenCV's own maps.
#pragma once

#include <benchmark/benchmark.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/rig.h"

namespace headloc::bench {

// Times StereoBM on left/right (raw BGR images of rig) after rectifying them outside the loop;
// the benchmark's argument is the thread count (cv::setNumThreads).
// The rectified grey pair StereoBM is given: OpenCV's maps, remap, then cvtColor.
inline void rectified_grey_pair(const Rig& rig, const cv::Mat& left, const cv::Mat& right,
                                cv::Mat& left_grey, cv::Mat& right_grey) {
  cv::Mat m1x, m1y, m2x, m2y, l, r;
  cv::initUndistortRectifyMap(rig.K1, rig.D1, rig.R1, rig.P1, rig.image_size, CV_16SC2, m1x, m1y);
  cv::initUndistortRectifyMap(rig.K2, rig.D2, rig.R2, rig.P2, rig.image_size, CV_16SC2, m2x, m2y);
  cv::remap(left, l, m1x, m1y, cv::INTER_LINEAR);
  cv::remap(right, r, m2x, m2y, cv::INTER_LINEAR);
  cv::cvtColor(l, left_grey, cv::COLOR_BGR2GRAY);
  cv::cvtColor(r, right_grey, cv::COLOR_BGR2GRAY);
}

inline void run_stereo_bm_alone(benchmark::State& state, const Rig& rig, const cv::Mat& left,
                                const cv::Mat& right) {
  cv::setNumThreads(static_cast<int>(state.range(0)));
  cv::Mat gl, gr, disp;
  rectified_grey_pair(rig, left, right, gl, gr);
  const cv::Ptr<cv::StereoBM> bm = cv::StereoBM::create(64, 9);
  for (auto _ : state) {
    bm->compute(gl, gr, disp);
    benchmark::DoNotOptimize(disp.data);
  }
}

}  // namespace headloc::bench
