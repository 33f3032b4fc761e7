// headloc locate: every head in a stereo pair, with its 3D centre (lib/head, docs/head.md).
#include <algorithm>
#include <cmath>
#include <iostream>
#include <optional>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/atomic_file.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/rig.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/skin/skin_model.h"

namespace headloc::app {
namespace {

double round_to(double v, int digits) {
  const double s = std::pow(10.0, digits);
  return std::round(v * s) / s;
}

// The locate JSON with "pose" added to each head (null where the estimator had too little
// depth) and "pose" to timing_ms.
std::string json_with_poses(const LocateResult& r,
                            const std::vector<std::optional<PoseEstimate>>& poses, double pose_ms) {
  nlohmann::ordered_json doc = nlohmann::ordered_json::parse(locate_json(r.heads, r.timing));
  for (size_t i = 0; i < poses.size(); ++i) {
    nlohmann::ordered_json& h = doc["heads"][i];
    if (!poses[i]) {
      h["pose"] = nullptr;
      continue;
    }
    const PoseEstimate& e = *poses[i];
    h["pose"] = {{"yaw_deg", round_to(e.angles_deg[0], 2)},
                 {"pitch_deg", round_to(e.angles_deg[1], 2)},
                 {"roll_deg", round_to(e.angles_deg[2], 2)},
                 {"confidence", round_to(e.min_confidence(), 3)},
                 {"confidence_per_angle",
                  {round_to(e.confidence[0], 3), round_to(e.confidence[1], 3),
                   round_to(e.confidence[2], 3)}}};
  }
  doc["timing_ms"]["pose"] = round_to(pose_ms, 3);
  return doc.dump() + "\n";
}

// An arrow from the box centre along the face direction seen in the image (yaw to image x,
// pitch to image -y), as long as the box is wide; orange when the pose is not confident.
void draw_pose(cv::Mat& image, const cv::Rect& box, const PoseEstimate& e) {
  constexpr double kDeg = 3.14159265358979323846 / 180.0;
  const cv::Point2d c(box.x + box.width / 2.0, box.y + box.height / 2.0);
  const double yaw = e.angles_deg[0] * kDeg, pitch = e.angles_deg[1] * kDeg;
  const cv::Point2d tip =
      c + box.width * cv::Point2d(std::sin(yaw) * std::cos(pitch), -std::sin(pitch));
  const cv::Scalar colour =
      e.min_confidence() >= 0.5 ? cv::Scalar(255, 200, 0) : cv::Scalar(0, 140, 255);
  cv::arrowedLine(image, c, tip, colour, 2, cv::LINE_AA, 0, 0.25);
  const std::string label = "y " + fixed(e.angles_deg[0], 0) + " p " + fixed(e.angles_deg[1], 0) +
                            " r " + fixed(e.angles_deg[2], 0) + " c " +
                            fixed(e.min_confidence(), 2);
  cv::putText(image, label, {box.x, box.y + box.height + 14}, cv::FONT_HERSHEY_SIMPLEX, 0.4, colour,
              1, cv::LINE_AA);
}

// --max-disparity: "auto" (from the rig, max_disparity_for_rig) or a count.
int parse_max_disparity(const std::string& text, const Rig& rig, double nearest_head_m) {
  if (text == "auto") return max_disparity_for_rig(rig, nearest_head_m);
  std::size_t used = 0;
  int n = 0;
  try {
    n = std::stoi(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || n < 1)
    throw OptionError("--max-disparity = " + text + ": expected auto or 1..1024");
  return n;
}

// What the command line names: the files, the repeat count and the pipeline's options.
struct LocateArgs {
  std::string rig_path, model_path, left_path, right_path, json_path, overlay_path, haar;
  std::string pose_model_path;
  int repeat = 1;
  std::string max_disparity = "auto";
  double nearest_head_m = 0.8;
  LocatePipelineOptions o = LocatePipelineOptions::workcell_defaults();
};

void add_locate_options(po::options_description& desc, LocateArgs& a) {
  LocatePipelineOptions& o = a.o;
  desc.add_options()("help,h", "show this help")("rig", po::value(&a.rig_path)->required(),
                                                 "rig file (headloc-calibrate)")(
      "skin-model", po::value(&a.model_path)->required(), "skin model (headloc-train-skin)")(
      "left", po::value(&a.left_path)->required(),
      "left image (raw, or rectified with --rectified)")(
      "right", po::value(&a.right_path)->required(), "right image, same size")(
      "json", po::value(&a.json_path)->required(), "heads and timings to write (JSON)")(
      "overlay", po::value(&a.overlay_path), "left rectified image with boxes, distances, scores")(
      "pose-model", po::value(&a.pose_model_path),
      "head pose model (headloc-train-pose): adds \"pose\" to each head and an arrow to the "
      "overlay")("rectified", "the pair is already rectified (skip the rig's remap)")(
      "max-disparity", po::value(&a.max_disparity)->default_value(a.max_disparity),
      "disparities 0..N-1 are searched: covers heads beyond f B / N; auto: from the rig, f B / "
      "--nearest-head rounded up to 16 (at most 256)")(
      "nearest-head", po::value(&a.nearest_head_m)->default_value(a.nearest_head_m),
      "with --max-disparity auto: the nearest head distance measured, metres")(
      "block", po::value(&o.disparity.block)->default_value(o.disparity.block), "SAD block side")(
      "presmooth",
      po::value(&o.disparity.presmooth_sigma)->default_value(o.disparity.presmooth_sigma),
      "Gaussian blur sigma of both grey views before matching, px (0 = off, else 0.3..3)")(
      "slice-thickness", value_with_default(&o.head.slice_thickness_m),
      "depth slice thickness, metres")("slice-step", value_with_default(&o.head.slice_step_m),
                                       "between slice centres, metres")(
      "min-depth", value_with_default(&o.head.min_depth_m), "nearest slice centre, metres")(
      "max-depth", value_with_default(&o.head.max_depth_m), "farthest slice centre, metres")(
      "t", value_with_default(&o.head.t),
      "eq. 10 weight of the shape term against the skin share, 0..1")(
      "threshold", value_with_default(&o.head.score_threshold), "score s a candidate needs")(
      "no-verify", "skip the depth verification")(
      "few-false-heads", "stricter verification: ~1.5% fewer heads, ~5x fewer false heads")(
      "min-below-fill", value_with_default(&o.head.min_below_fill),
      "share of the strip under a head (its shoulders) at its depth or nearer, 0..1 (0 = off)")(
      "max-level-share", value_with_default(&o.head.max_level_share),
      "share of a head's surroundings that may be a surface at its height just beside it, 0..1 "
      "(1 = off: heads beside a bench or machine top at head height are then kept)")(
      "no-geometry", "do not prune the search by head height above the floor")(
      "haar", po::value(&a.haar),
      "confirm heads with this OpenCV Haar cascade (haarcascade_frontalface_default.xml)")(
      "repeat", po::value(&a.repeat)->default_value(1),
      "run K times and print the per-run time of each stage (ms: min, median) to stderr");
}

// The switches: --few-false-heads (the preset, then the thresholds given explicitly on the
// command line), --rectified, --no-verify, --no-geometry, --haar.
void apply_switches(const po::variables_map& vm, const std::string& haar,
                    LocatePipelineOptions& o) {
  if (vm.count("few-false-heads")) {
    const HeadLocatorOptions given = o.head;
    o.head = HeadLocatorOptions::few_false_heads();
    if (!vm["threshold"].defaulted()) o.head.score_threshold = given.score_threshold;
    if (!vm["min-below-fill"].defaulted()) o.head.min_below_fill = given.min_below_fill;
    if (!vm["max-level-share"].defaulted()) o.head.max_level_share = given.max_level_share;
    o.head.t = given.t;
    o.head.slice_thickness_m = given.slice_thickness_m;
    o.head.slice_step_m = given.slice_step_m;
    o.head.min_depth_m = given.min_depth_m;
    o.head.max_depth_m = given.max_depth_m;
  }
  if (vm.count("rectified")) o.rectify = false;
  if (vm.count("no-verify")) o.head.verify = false;
  if (vm.count("no-geometry")) o.head.use_geometry = false;
  o.head.haar_cascade = haar;
}

// The per-run times of --repeat (ms), each sorted.
struct RepeatTimes {
  std::vector<double> total, heads;
};

RepeatTimes run_repeated(LocatePipeline& pipeline, const cv::Mat& left, const cv::Mat& right,
                         int repeat) {
  RepeatTimes t;
  for (int k = 0; k < repeat; ++k) {
    const LocateResult& r = pipeline.run(left, right);
    t.total.push_back(r.timing.total_ms);
    t.heads.push_back(r.timing.heads_ms);
  }
  std::sort(t.total.begin(), t.total.end());
  std::sort(t.heads.begin(), t.heads.end());
  return t;
}

// One pose per head (nullopt where the estimator had too little depth), and their total time.
struct HeadPoses {
  std::vector<std::optional<PoseEstimate>> poses;
  double ms = 0.0;
};

HeadPoses estimate_poses(const PoseEstimator& pose, const LocateResult& r) {
  HeadPoses p;
  for (const HeadDetection& h : r.heads.heads) {
    p.poses.push_back(
        pose.estimate(r.disparity, r.disparity_valid, r.left_rectified, h.center_left));
    if (p.poses.back()) p.ms += p.poses.back()->ms;
  }
  return p;
}

void print_heads(const std::vector<HeadDetection>& heads) {
  std::cout << heads.size() << " head" << (heads.size() == 1 ? "" : "s") << "\n";
  for (const HeadDetection& h : heads) {
    std::cout << "  centre [" << h.center_left[0] << ", " << h.center_left[1] << ", "
              << h.center_left[2] << "] m, distance " << cv::norm(h.center_left) << " m, score "
              << h.score << ", box " << h.box.x << " " << h.box.y << " " << h.box.width << " "
              << h.box.height << "\n";
  }
}

}  // namespace

int locate_command(int argc, char** argv) {
  po::options_description desc("headloc locate options");
  LocateArgs a;
  add_locate_options(desc, a);
  po::variables_map vm;
  if (!parse_command_line(argc, argv, desc, vm,
                          "headloc locate --rig RIG --skin-model MODEL --left L --right R --json "
                          "OUT.json [--overlay O.png] [--pose-model M]"))
    return 0;
  require_option(a.repeat >= 1 && a.repeat <= 10000, "--repeat", std::to_string(a.repeat),
                 "1..10000");
  LocatePipelineOptions& o = a.o;
  apply_switches(vm, a.haar, o);

  const Rig rig = read_rig(a.rig_path);
  o.disparity.max_disparity = parse_max_disparity(a.max_disparity, rig, a.nearest_head_m);
  const SkinModel model = read_skin_model(a.model_path);
  const cv::Mat left = load_image(a.left_path, ImageMode::kColor);
  const cv::Mat right = load_image(a.right_path, ImageMode::kColor);
  require_same_shape(left, right, "--left and --right");
  require_image_size(rig, left.size(), a.left_path);
  LocatePipeline pipeline(rig, model, o);
  std::optional<PoseEstimator> pose;
  if (!a.pose_model_path.empty()) {
    pose.emplace(PoseModel::read(a.pose_model_path), PoseCamera::from_rig(rig));
  }
  const RepeatTimes times = run_repeated(pipeline, left, right, a.repeat);
  const LocateResult& r = pipeline.run(left, right);
  HeadPoses poses;
  if (pose) {
    poses = estimate_poses(*pose, r);
    write_text_atomic(a.json_path, json_with_poses(r, poses.poses, poses.ms));
  } else {
    write_locate_json(a.json_path, r.heads, r.timing);
  }
  if (!a.overlay_path.empty()) {
    cv::Mat overlay = draw_heads(r.left_rectified, r.heads.heads);
    for (size_t i = 0; i < poses.poses.size(); ++i) {
      if (poses.poses[i]) draw_pose(overlay, r.heads.heads[i].box, *poses.poses[i]);
    }
    save_image(a.overlay_path, overlay);
  }
  print_heads(r.heads.heads);
  if (a.repeat > 1) {
    std::cerr << "locate: total ms min " << times.total.front() << ", median "
              << times.total[times.total.size() / 2] << "; heads ms min " << times.heads.front()
              << ", median " << times.heads[times.heads.size() / 2] << " (" << a.repeat
              << " runs)\n";
  }
  return 0;
}

}  // namespace headloc::app
