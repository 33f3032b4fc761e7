// Stereo calibration against OpenCV on the same corners: headloc (calibrateCamera initial
// estimate + joint Ceres refinement) and OpenCV (calibrateCamera for each camera +
// stereoCalibrate with CALIB_USE_INTRINSIC_GUESS, the k1 k2 p1 p2 k3 model), both on one thread,
// on the real pairs of data/calib (corners detected once). The stereo RMS of each is a counter.
//
//   build/bin/calib_bench --benchmark_min_time=1
// Report the ratios headloc / OpenCV of the same run (time and rms_px).
#include <benchmark/benchmark.h>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>

#include "headloc/calib/calibrate_files.h"

namespace {

struct Set {
  headloc::BoardSpec board;
  headloc::DetectedViews detected;
};

const Set& set(int which) {
  static const Set sets[2] = {
      [] {
        Set s{headloc::parse_board("9x6", 0.025), {}};
        const std::string dir = std::string(HEADLOC_SOURCE_DIR) + "/data/calib/opencv-samples/";
        s.detected = headloc::detect_views(
            headloc::match_pairs(headloc::expand_glob(dir + "left*.jpg", "left"),
                                 headloc::expand_glob(dir + "right*.jpg", "right")),
            s.board, {}, 3);
        return s;
      }(),
      [] {
        Set s{headloc::parse_board("9x6", 0.02423), {}};
        const std::string dir = std::string(HEADLOC_SOURCE_DIR) + "/data/calib/sourishg-set1/";
        s.detected = headloc::detect_views(
            headloc::match_pairs(headloc::expand_glob(dir + "left*.jpg", "left"),
                                 headloc::expand_glob(dir + "right*.jpg", "right")),
            s.board, {}, 3);
        return s;
      }()};
  return sets[which];
}

const char* name(int which) { return which == 0 ? "opencv-samples" : "sourishg-set1"; }

// range(0): data set; range(1): 1 = headloc defaults (outlier rounds, covariance), 0 = one solve
// of every view without covariance (what OpenCV does).
void BM_Headloc(benchmark::State& state) {
  cv::setNumThreads(1);
  const Set& s = set(static_cast<int>(state.range(0)));
  headloc::StereoCalibrationOptions o;
  o.drop_outliers = state.range(1) != 0;
  o.compute_uncertainty = state.range(1) != 0;
  double rms = 0;
  int used = 0;
  for (auto _ : state) {
    const auto r = headloc::calibrate_stereo(s.detected.views, s.board, s.detected.image_size, o);
    rms = r.rms_px;
    used = r.used_view_count();
  }
  state.counters["rms_px"] = rms;
  state.counters["views"] = used;
  state.SetLabel(std::string(name(static_cast<int>(state.range(0)))) +
                 (state.range(1) ? ", defaults (drop outliers, covariance)" : ", all views"));
}

void BM_OpenCV(benchmark::State& state) {
  cv::setNumThreads(1);
  const Set& s = set(static_cast<int>(state.range(0)));
  const auto object = headloc::board_object_points(s.board);
  const std::vector<std::vector<cv::Point3f>> obj(s.detected.views.size(), object);
  std::vector<std::vector<cv::Point2f>> l, r;
  for (const auto& v : s.detected.views) {
    l.push_back(v.left);
    r.push_back(v.right);
  }
  double rms = 0;
  for (auto _ : state) {
    cv::Mat k1, d1, k2, d2, rot, t, e, f;
    std::vector<cv::Mat> rv, tv;
    cv::calibrateCamera(obj, l, s.detected.image_size, k1, d1, rv, tv);
    cv::calibrateCamera(obj, r, s.detected.image_size, k2, d2, rv, tv);
    rms = cv::stereoCalibrate(
        obj, l, r, k1, d1, k2, d2, s.detected.image_size, rot, t, e, f,
        cv::CALIB_USE_INTRINSIC_GUESS,
        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-9));
  }
  state.counters["rms_px"] = rms;
  state.counters["views"] = static_cast<double>(s.detected.views.size());
  state.SetLabel(std::string(name(static_cast<int>(state.range(0)))) + ", all views");
}

}  // namespace

BENCHMARK(BM_Headloc)
    ->Args({0, 0})
    ->Args({0, 1})
    ->Args({1, 0})
    ->Args({1, 1})
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_OpenCV)->Arg(0)->Arg(1)->Unit(benchmark::kMillisecond);
BENCHMARK_MAIN();
