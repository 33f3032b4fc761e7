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
  return o;
}

HeadLocatorOptions monitor_head_options(const LocatePipelineOptions& options) {
  HeadLocatorOptions o = head_options_for(options.head, options.disparity);
  o.same_person_radius_m = 0;
  return o;
}

HeadPerception::HeadPerception(const Rig& rig, const SkinModel& skin_model,
                               const LocatePipelineOptions& options)
    : rig_(rig),
      options_(options),
      rectifier_(rig),
      disparity_(options.disparity),
      skin_classifier_(skin_model, options.skin),
      locator_(rig, monitor_head_options(options)) {
  options_.validate();
}

void HeadPerception::warm_up() {
  StereoFrame f;
  f.left = cv::Mat(rig_.image_size, CV_8UC3);
  cv::randu(f.left, cv::Scalar::all(0), cv::Scalar::all(255));
  f.right = f.left.clone();
  f.name = "warm-up";
  process(f, SearchPlan{});
}

std::string HeadPerception::describe() const {
  std::ostringstream os;
  os << "rectify + SAD disparity (max " << options_.disparity.max_disparity << ", block "
     << options_.disparity.block << ") + skin model + head locator";
  return os.str();
}

PerceptionResult HeadPerception::process(const StereoFrame& frame, const SearchPlan& search) {
  Stopwatch total, watch;
  PerceptionResult out;
  require_same_shape(frame.left, frame.right, "the stereo pair " + frame.name);
  require_image_size(rig_, frame.left.size(), "frame " + frame.name);
  rectifier_.rectify(frame.left, frame.right, left_rect_, right_rect_);
  out.left_rectified = left_rect_;  // shares the buffer: valid until the next frame
  out.stage_ms.emplace_back("rectify", watch.elapsed_ms());
  watch.restart();
  const DisparityResult& d = disparity_.compute(left_rect_, right_rect_);
  out.disparity = d.disparity;
  out.stage_ms.emplace_back("disparity", watch.elapsed_ms());
  watch.restart();
  skin_classifier_.classify(left_rect_, skin_);
  if (!search.full_frame) {
    roi_mask_.create(skin_.size(), CV_8U);
    roi_mask_.setTo(0);
    for (const cv::Rect& r : search.rois) roi_mask_(r & cv::Rect({0, 0}, skin_.size())).setTo(255);
    cv::bitwise_and(skin_, roi_mask_, skin_);
  }
  out.stage_ms.emplace_back("skin", watch.elapsed_ms());
  watch.restart();
  const HeadLocatorResult heads = locator_.locate(left_rect_, out.disparity, skin_, right_rect_);
  out.stage_ms.emplace_back("heads", watch.elapsed_ms());
  for (const HeadDetection& h : heads.heads) out.heads.push_back({h.center_left, h.box, h.score});
  // Coverage from the measured (pre-interpolation) disparities: interpolation would hide a
  // collapse (a covered lens gives a dense but meaningless map).
  out.disparity_valid = d.valid;  // shares the engine's buffer: valid until the next frame
  out.disparity_coverage = d.valid.empty() ? disparity_coverage(out.disparity, 4)
                                           : static_cast<double>(cv::countNonZero(d.valid)) /
                                                 static_cast<double>(d.valid.total());
  out.time_ms = total.elapsed_ms();
  return out;
}

}  // namespace headloc
