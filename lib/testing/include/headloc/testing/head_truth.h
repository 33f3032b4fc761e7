// Scoring head detections against a synthetic scene's ground truth (for tests, the evaluation
// program and benchmarks). A visible head (visible_fraction >= min_visible_fraction) is found when
// a detection's 3D centre lies within max_center_error_m of its true centre; each detection finds
// at most one head (greedy, nearest first). A detection that finds no head is false, unless it is
// within max_center_error_m of a barely visible head (then it is ignored). A false detection whose
// box centre shows a poster counts as a poster hit.
#pragma once

#include <vector>

#include <opencv2/core.hpp>

#include "headloc/testing/synthetic_scene.h"

namespace headloc {

struct HeadMatchOptions {
  double max_center_error_m = 0.10;   // metres; > 0
  double min_visible_fraction = 0.5;  // heads less visible than this are not required; 0..1
};

struct HeadMatchResult {
  int truth_heads = 0;                  // visible heads required
  int found = 0;                        // of those, found
  int false_heads = 0;                  // detections matching no head
  int poster_hits = 0;                  // of the false ones, on a poster
  int posters_visible = 0;              // posters with at least 50 visible pixels
  std::vector<double> center_errors_m;  // of the found heads
  std::vector<int> truth_of_detection;  // per detection: index into scene.heads, or -1
  HeadMatchResult& operator+=(const HeadMatchResult& other);
};

HeadMatchResult match_heads(const SyntheticScene& scene, const std::vector<cv::Vec3d>& centers,
                            const std::vector<cv::Rect>& boxes,
                            const HeadMatchOptions& options = {});

}  // namespace headloc
