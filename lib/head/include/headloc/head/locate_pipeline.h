// The whole `headloc locate` path for one stereo pair: rectify (rig maps) -> disparity (SAD
// engine) -> skin mask (trained model, dilated) -> HeadLocator. Also the JSON and overlay outputs
// of `headloc locate` (DESIGN.md):
//   {"heads": [{"box": [left, top, width, height], "center": [x, y, z], "score": s, ...}],
//    "timing_ms": {"rectify": ..., "disparity": ..., "skin": ..., "heads": ..., "total": ...}}
// boxes in left rectified pixels, centres in metres in the left rectified frame.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/head/head_locator.h"
#include "headloc/skin/skin_model.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/rectifier.h"

namespace headloc {

struct LocatePipelineOptions {
  bool rectify = true;         // false: the pair is already rectified (synthetic, replay)
  DisparityOptions disparity;  // max_disparity must cover the nearest head (f B / z_min)
  SkinClassifierOptions skin;
  HeadLocatorOptions head;

  // The defaults headloc uses for 640x480 workcell rigs (max disparity 64, block 9).
  static LocatePipelineOptions workcell_defaults();
  // Throws OptionError naming the field ("disparity.block = 4: ...").
  void validate() const;
};

// head with unreliable_left_px raised to the engine's max_disparity (the columns at the left edge
// that the right view does not see), matching_radius_px to its block / 2 and threads to its
// thread count; every pipeline that feeds the engine's output to a HeadLocator builds the
// locator's options with it.
HeadLocatorOptions head_options_for(const HeadLocatorOptions& head, const DisparityOptions& disp);

// The disparity range that measures a head as near as nearest_m: f B / nearest_m rounded up to
// a multiple of 16, at least 16, at most 256 and below the image width (a rig whose f B needs
// more is clamped: nearer heads are then beyond the range). A fixed 64 misses every head nearer
// than f B / 64: 2.5 m on a 1280x720 ceiling rig with f 900 px and a 0.18 m baseline (docs/head.md
// "Near heads beyond the disparity range"). Throws OptionError for nearest_m <= 0 or a rig
// without a baseline.
int max_disparity_for_rig(const Rig& rig, double nearest_m);

struct LocateTiming {
  double rectify_ms = 0, disparity_ms = 0, skin_ms = 0, heads_ms = 0, total_ms = 0;
  DisparityTiming disparity_stages;  // the disparity engine's own breakdown of disparity_ms
};

struct LocateResult {
  HeadLocatorResult heads;
  cv::Mat left_rectified;  // 8-bit BGR (the skin model's input)
  // 8-bit grey of the rectified pair: what the disparity and the head locator's grey patches
  // read. When rectifying, the right image is converted before it is remapped
  // (Rectifier::rectify_colour_and_grey); the right image is never remapped in colour.
  cv::Mat left_grey, right_grey;
  cv::Mat disparity;        // CV_32FC1, +inf invalid
  cv::Mat disparity_valid;  // CV_8UC1, 255 where measured (not interpolated)
  cv::Mat skin;             // CV_8UC1, 255 skin
  LocateTiming timing;
};

// Built once per rig, skin model and options; run() per frame. Not thread-safe (the disparity
// engine owns its buffers): one pipeline per thread.
class LocatePipeline {
 public:
  // Throws OptionError / Error for bad options, rig or model.
  LocatePipeline(const Rig& rig, const SkinModel& skin_model, const LocatePipelineOptions& options);
  // left, right: raw (or rectified, when options.rectify is false) 8-bit BGR images of the rig's
  // size. Throws Error naming the image for a wrong size or type (name: how the pair is called in
  // messages). search_rois (optional): heads are searched only inside these rectangles (the skin
  // mask is cleared outside them; the disparity stays full-frame). The result's images share the
  // pipeline's buffers: valid until the next run().
  const LocateResult& run(const cv::Mat& left, const cv::Mat& right,
                          const std::vector<cv::Rect>* search_rois = nullptr,
                          const std::string& name = "the stereo pair");

  const HeadLocator& locator() const { return locator_; }

 private:
  Rig rig_;
  LocatePipelineOptions options_;
  Rectifier rectifier_;
  DisparityEngine disparity_;
  SkinClassifier skin_;
  HeadLocator locator_;
  LocateResult result_;
  cv::Mat roi_mask_;
};

// The JSON document of `headloc locate` (nlohmann ordered_json: the fields in the order above,
// numbers rounded to 4 decimals, timings to 3; non-finite numbers are null).
std::string locate_json(const HeadLocatorResult& heads, const LocateTiming& timing);
// Writes it atomically. Throws FileError.
void write_locate_json(const std::filesystem::path& path, const HeadLocatorResult& heads,
                       const LocateTiming& timing);

// The left image with each head's box, distance (m) and score drawn on it.
cv::Mat draw_heads(const cv::Mat& left_bgr, const std::vector<HeadDetection>& heads);

}  // namespace headloc
