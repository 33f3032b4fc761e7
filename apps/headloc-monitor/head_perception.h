// The real perception pipeline of the monitor: LocatePipeline (rectify with the rig maps, SAD
// disparity, trained skin model, HeadLocator on the measured pixels) with the monitor's head
// options -- DESIGN.md's "one frame through the monitor".
//
// The Kalman ROI search (depth-verified-tracking-head-pose.txt, III.C) is applied to the head
// search: when the plan is not full-frame, the skin mask is cleared outside the tracks' ROIs, so
// the depth slices and windows outside them are never searched. Disparity stays full-frame: the
// presence check and the coverage fault need all of it.
//
// With a pose estimator (attention on: config.attention.pose_model) each head also gets its pose
// (PoseEstimator on the head window of the measured disparity and the left rectified image). An
// estimator that throws on a head gives that head no pose (unknown attention) and a line in
// PerceptionResult::pose_errors: pose is an aid and never fails the frame.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "headloc/core/rig.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/monitor/config.h"
#include "headloc/monitor/perception.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/skin/skin_model.h"

namespace headloc {

// options.head adjusted for the monitor: unreliable_left_px from the disparity engine, and one
// head per person off (a safety monitor must not drop a kneeling worker beside a standing one).
// The workcell defaults with a cell's head settings (the config's `heads` section) applied.
LocatePipelineOptions monitor_pipeline_options(const HeadSettings& heads);

HeadLocatorOptions monitor_head_options(const LocatePipelineOptions& options);

// The pose of each head (nullopt where the window has too little measured depth or the estimator
// threw: then errors gets "head N: what"). Images as PoseEstimator::estimate.
void estimate_head_poses(const PoseEstimator& estimator, const cv::Mat& disparity,
                         const cv::Mat& measured, const cv::Mat& left,
                         std::vector<HeadObservation>& heads, std::vector<std::string>& errors);

// The tracker's pose measurement of an estimate: its angles and per-angle confidence.
PoseMeasurement pose_measurement(const PoseEstimate& estimate);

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
  // Estimates each head's pose with this model (and estimator options) from now on (attention
  // on); throws Error for a model that is not trained.
  void enable_pose(PoseModel model, const PoseEstimatorOptions& options = {});
  bool pose_enabled() const { return pose_.has_value(); }

  // The last frame's intermediate images (for the recorder of annotated views and tests).
  const cv::Mat& left_rectified() const { return last_ ? last_->left_rectified : empty_; }
  const cv::Mat& skin() const { return last_ ? last_->skin : empty_; }
  // The last frame's stage times (disparity_stages: the disparity engine's breakdown).
  LocateTiming last_timing() const { return last_ ? last_->timing : LocateTiming{}; }

 private:
  Rig rig_;
  LocatePipelineOptions options_;
  LocatePipeline pipeline_;
  std::optional<PoseEstimator> pose_;
  const LocateResult* last_ = nullptr;
  cv::Mat empty_;
};

}  // namespace headloc
