#include "headloc/head/locate_pipeline.h"

#include <cmath>
#include <cstdio>
#include <functional>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"

namespace headloc {
namespace {

std::string num(double v, int precision) {
  if (!std::isfinite(v)) return "null";
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", precision, v);
  return buf;
}

void prefix_errors(const std::string& prefix, const std::function<void()>& fn) {
  try {
    fn();
  } catch (const OptionError& e) {
    throw OptionError(prefix + e.what());
  }
}

}  // namespace

HeadLocatorOptions head_options_for(const HeadLocatorOptions& head, const DisparityOptions& disp) {
  HeadLocatorOptions o = head;
  o.unreliable_left_px = std::max(o.unreliable_left_px, disp.max_disparity);
  return o;
}

LocatePipelineOptions LocatePipelineOptions::workcell_defaults() {
  LocatePipelineOptions o;
  o.disparity.max_disparity = 64;
  o.disparity.block = 9;
  return o;
}

void LocatePipelineOptions::validate() const {
  prefix_errors("disparity.", [&] { disparity.validate(); });
  prefix_errors("skin.", [&] { skin.validate(); });
  prefix_errors("head.", [&] { head.validate(); });
}

LocatePipeline::LocatePipeline(const Rig& rig, const SkinModel& skin_model,
                               const LocatePipelineOptions& options)
    : rig_(rig),
      options_((options.validate(), options)),
      rectifier_(rig),
      disparity_(options.disparity),
      skin_(skin_model, options.skin),
      locator_(rig, head_options_for(options.head, options.disparity)) {}

const LocateResult& LocatePipeline::run(const cv::Mat& left, const cv::Mat& right) {
  Stopwatch total, watch;
  require_same_shape(left, right, "the stereo pair");
  require_image_size(rig_, left.size(), "the left image");
  if (left.type() != CV_8UC3) {
    throw Error("the left image is " + describe(left) + ", expected 8-bit BGR");
  }
  LocateResult& r = result_;
  if (options_.rectify) {
    rectifier_.rectify(left, right, r.left_rectified, r.right_rectified);
  } else {
    r.left_rectified = left;
    r.right_rectified = right;
  }
  r.timing.rectify_ms = watch.elapsed_ms();
  watch.restart();
  const DisparityResult& d = disparity_.compute(r.left_rectified, r.right_rectified);
  r.disparity = d.disparity;
  r.timing.disparity_ms = watch.elapsed_ms();
  watch.restart();
  skin_.classify(r.left_rectified, r.skin);
  r.timing.skin_ms = watch.elapsed_ms();
  watch.restart();
  r.heads = locator_.locate(r.left_rectified, r.disparity, r.skin, r.right_rectified);
  r.timing.heads_ms = watch.elapsed_ms();
  r.timing.total_ms = total.elapsed_ms();
  return r;
}

std::string locate_json(const HeadLocatorResult& heads, const LocateTiming& timing) {
  std::ostringstream os;
  os << "{\"heads\": [";
  for (size_t i = 0; i < heads.heads.size(); ++i) {
    const HeadDetection& h = heads.heads[i];
    os << (i ? ",\n  " : "\n  ") << "{\"box\": [" << h.box.x << ", " << h.box.y << ", "
       << h.box.width << ", " << h.box.height << "], \"center\": [" << num(h.center_left[0], 4)
       << ", " << num(h.center_left[1], 4) << ", " << num(h.center_left[2], 4)
       << "], \"score\": " << num(h.score, 4)
       << ", \"distance_m\": " << num(cv::norm(h.center_left), 4)
       << ", \"correlation\": " << num(h.correlation, 4)
       << ", \"skin_share\": " << num(h.skin_share, 4) << ", \"relief_m\": " << num(h.relief_m, 4)
       << ", \"height_m\": " << num(h.height_m, 4) << "}";
  }
  os << (heads.heads.empty() ? "" : "\n")
     << "],\n \"timing_ms\": {\"rectify\": " << num(timing.rectify_ms, 3)
     << ", \"disparity\": " << num(timing.disparity_ms, 3)
     << ", \"skin\": " << num(timing.skin_ms, 3) << ", \"heads\": " << num(timing.heads_ms, 3)
     << ", \"heads_prepare\": " << num(heads.timing.prepare_ms, 3)
     << ", \"heads_search\": " << num(heads.timing.search_ms, 3)
     << ", \"heads_verify\": " << num(heads.timing.verify_ms, 3)
     << ", \"total\": " << num(timing.total_ms, 3)
     << "},\n \"search\": {\"slices\": " << heads.slices_searched
     << ", \"windows_total\": " << heads.windows_total
     << ", \"windows_in_geometry\": " << heads.windows_in_geometry
     << ", \"windows_scored\": " << heads.windows_scored
     << ", \"floor_known\": " << (heads.floor_known ? "true" : "false") << "}}\n";
  return os.str();
}

void write_locate_json(const std::filesystem::path& path, const HeadLocatorResult& heads,
                       const LocateTiming& timing) {
  write_text_atomic(path, locate_json(heads, timing));
}

cv::Mat draw_heads(const cv::Mat& left_bgr, const std::vector<HeadDetection>& heads) {
  cv::Mat out;
  if (left_bgr.channels() == 1) {
    cv::cvtColor(left_bgr, out, cv::COLOR_GRAY2BGR);
  } else {
    out = left_bgr.clone();
  }
  for (const HeadDetection& h : heads) {
    cv::rectangle(out, h.box, {0, 255, 0}, 2);
    const std::string label = num(cv::norm(h.center_left), 2) + " m  " + num(h.score, 2);
    int base = 0;
    const cv::Size ts = cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, 0.45, 1, &base);
    const cv::Point org(h.box.x, std::max(ts.height + 2, h.box.y - 4));
    cv::rectangle(out, org + cv::Point(-1, base), org + cv::Point(ts.width + 1, -ts.height - 1),
                  {0, 0, 0}, cv::FILLED);
    cv::putText(out, label, org, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 255, 0}, 1, cv::LINE_AA);
  }
  return out;
}

}  // namespace headloc
