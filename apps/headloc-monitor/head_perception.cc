#include "head_perception.h"

#include <sstream>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"
#include "headloc/monitor/foreground.h"

namespace headloc {

// The head locator's options for the monitor: one head per person is off. The rule drops the
// lower of two heads standing within 0.4 m of each other as a shoulder; a kneeling worker beside
// a standing one would be dropped and the nearest distance could come out up to 0.4 m too large.
// A shoulder kept as a head lies beside its own head, so it can only make the state stricter.
LocatePipelineOptions monitor_pipeline_options(const HeadSettings& heads) {
  LocatePipelineOptions o = LocatePipelineOptions::workcell_defaults();
  if (heads.score_threshold) o.head.score_threshold = *heads.score_threshold;
  if (heads.min_below_fill) o.head.min_below_fill = *heads.min_below_fill;
  if (heads.max_level_share) o.head.max_level_share = *heads.max_level_share;
  if (heads.centre_front_window_m) o.head.centre_front_window_m = *heads.centre_front_window_m;
  return o;
}

HeadLocatorOptions monitor_head_options(const LocatePipelineOptions& options) {
  HeadLocatorOptions o = head_options_for(options.head, options.disparity);
  o.same_person_radius_m = 0;
  return o;
}

namespace {

// The pipeline's options for the monitor: monitor_head_options (one head per person off); the
// monitor's frames are raw camera images, always rectified.
LocatePipelineOptions with_monitor_heads(LocatePipelineOptions options) {
  options.validate();
  options.head = monitor_head_options(options);
  options.rectify = true;
  return options;
}

}  // namespace

PoseMeasurement pose_measurement(const PoseEstimate& estimate) {
  PoseMeasurement m;
  m.angles_deg = estimate.angles_deg;
  m.confidence = estimate.confidence;
  return m;
}

void estimate_head_poses(const PoseEstimator& estimator, const cv::Mat& disparity,
                         const cv::Mat& measured, const cv::Mat& left,
                         std::vector<HeadObservation>& heads, std::vector<std::string>& errors) {
  for (std::size_t i = 0; i < heads.size(); ++i) {
    HeadObservation& h = heads[i];
    h.pose.reset();
    try {
      if (const std::optional<PoseEstimate> e =
              estimator.estimate(disparity, measured, left, h.center_left))
        h.pose = pose_measurement(*e);
    } catch (const std::exception& e) {
      errors.push_back("head " + std::to_string(i) + ": " + e.what());
    }
  }
}

HeadPerception::HeadPerception(const Rig& rig, const SkinModel& skin_model,
                               const LocatePipelineOptions& options)
    : rig_(rig), options_(options), pipeline_(rig, skin_model, with_monitor_heads(options)) {}

void HeadPerception::warm_up() {
  StereoFrame f;
  f.left = cv::Mat(rig_.image_size, CV_8UC3);
  cv::randu(f.left, cv::Scalar::all(0), cv::Scalar::all(255));
  f.right = f.left.clone();
  f.name = "warm-up";
  process(f, SearchPlan{});
}

void HeadPerception::enable_pose(PoseModel model, const PoseEstimatorOptions& options) {
  if (!model.trained()) throw Error("HeadPerception::enable_pose: the pose model is not trained");
  pose_.emplace(std::move(model), PoseCamera::from_rig(rig_), options);
}

std::string HeadPerception::describe() const {
  std::ostringstream os;
  os << "rectify + SAD disparity (max " << options_.disparity.max_disparity << ", block "
     << options_.disparity.block << ") + skin model + head locator";
  if (pose_) os << " + head pose";
  return os.str();
}

PerceptionResult HeadPerception::process(const StereoFrame& frame, const SearchPlan& search) {
  Stopwatch total;
  PerceptionResult out;
  const LocateResult& r =
      pipeline_.run(frame.left, frame.right, search.full_frame ? nullptr : &search.rois,
                    "the stereo pair " + frame.name);
  last_ = &r;
  // The images share the pipeline's buffers: valid until the next frame.
  out.left_rectified = r.left_rectified;
  out.disparity = r.disparity;
  out.stage_ms = {{"rectify", r.timing.rectify_ms},
                  {"disparity", r.timing.disparity_ms},
                  {"skin", r.timing.skin_ms},
                  {"heads", r.timing.heads_ms}};
  for (const HeadDetection& h : r.heads.heads)
    out.heads.emplace_back(h.center_left, h.box, h.score);
  if (pose_) {
    Stopwatch pose_watch;
    estimate_head_poses(*pose_, r.disparity, r.disparity_valid, r.left_rectified, out.heads,
                        out.pose_errors);
    out.stage_ms.emplace_back("pose", pose_watch.elapsed_ms());
  }
  // Coverage from the measured (pre-interpolation) disparities: interpolation would hide a
  // collapse (a covered lens gives a dense but meaningless map).
  out.disparity_valid = r.disparity_valid;
  out.disparity_coverage = r.disparity_valid.empty()
                               ? disparity_coverage(out.disparity, 4)
                               : static_cast<double>(cv::countNonZero(r.disparity_valid)) /
                                     static_cast<double>(r.disparity_valid.total());
  out.time_ms = total.elapsed_ms();
  return out;
}

}  // namespace headloc
