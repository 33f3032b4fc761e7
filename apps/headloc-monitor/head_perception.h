// The real perception pipeline of the monitor: LocatePipeline (rectify with the rig maps, SAD
// disparity, trained skin model, HeadLocator on the measured pixels) with the monitor's head
// options -- DESIGN.md's "one frame through the monitor".
//
// The Kalman ROI search (depth-verified-tracking-head-pose.txt, III.C) is applied to the head
// search: when the plan is not full-frame, the skin mask is cleared outside the tracks' ROIs, so
// the depth slices and windows outside them are never searched. Disparity stays full-frame: the
// presence check and the coverage fault need all of it.
#pragma once

#include <memory>
#include <string>

#include "headloc/core/rig.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/perception.h"
#include "headloc/skin/skin_model.h"

namespace headloc {

// options.head adjusted for the monitor: unreliable_left_px from the disparity engine, and one
// head per person off (a safety monitor must not drop a kneeling worker beside a standing one).
// The workcell defaults with a cell's head settings (the config's `heads` section) applied.
LocatePipelineOptions monitor_pipeline_options(const HeadSettings& heads);

HeadLocatorOptions monitor_head_options(const LocatePipelineOptions& options);

class HeadPerception : public PerceptionPipeline {
 public:
  // Throws Error / OptionError for a bad rig, model or options.
  HeadPerception(const Rig& rig, const SkinModel& skin_model,
                 const LocatePipelineOptions& options = LocatePipelineOptions::workcell_defaults());
  PerceptionResult process(const StereoFrame& frame, const SearchPlan& search) override;
  std::string describe() const override;
  // Runs one synthetic frame through every stage, so that buffers, tables and thread pools exist
  // before the first camera frame (whose processing would otherwise take 3-4x longer).
  void warm_up();

  // The last frame's intermediate images (for the recorder of annotated views and tests).
  const cv::Mat& left_rectified() const { return last_ ? last_->left_rectified : empty_; }
  const cv::Mat& skin() const { return last_ ? last_->skin : empty_; }

 private:
  Rig rig_;
  LocatePipelineOptions options_;
  LocatePipeline pipeline_;
  const LocateResult* last_ = nullptr;
  cv::Mat empty_;
};

}  // namespace headloc
