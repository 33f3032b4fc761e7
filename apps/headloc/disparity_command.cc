// headloc disparity: dense disparity of a stereo pair (rectified, or raw with --rig).
#include <algorithm>
#include <iomanip>
#include <iostream>
#include <optional>
#include <vector>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/image_io.h"
#include "headloc/core/pfm.h"
#include "headloc/core/rig.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/disparity_image.h"
#include "headloc/stereo/evaluation.h"
#include "headloc/stereo/rectifier.h"
#include "headloc/stereo/triangulation.h"

namespace headloc::app {

void add_disparity_options(po::options_description& desc, DisparityOptions& o) {
  desc.add_options()("prefilter", po::value<std::string>()->default_value("xsobel"),
                     "what SAD compares: xsobel (clipped x-derivative) or none (raw grey)")(
      "prefilter-cap", po::value(&o.prefilter_cap)->default_value(o.prefilter_cap),
      "clip of the x-derivative, 1..127")(
      "max-disparity", po::value(&o.max_disparity)->required(),
      "N: disparities 0..N-1 are searched (1..1024, below the image width)")(
      "block", po::value(&o.block)->default_value(o.block), "SAD window side B (odd, 3..15)")(
      "presmooth", po::value(&o.presmooth_sigma)->default_value(o.presmooth_sigma),
      "Gaussian blur sigma of both grey views before matching, px (0 = off, else 0.3..3)")(
      "interest-k", po::value(&o.interest_k)->default_value(o.interest_k),
      "interest operator block size k (1, 3, 9, 27)")(
      "interest-threshold", po::value(&o.interest_threshold)->default_value(o.interest_threshold),
      "interest operator threshold t in grey levels (0 = off)")(
      "lr-tolerance", po::value(&o.left_right_tolerance)->default_value(o.left_right_tolerance),
      "left-right check tolerance, px")("no-lr-check", "disable the left-right check")(
      "uniqueness", po::value(&o.uniqueness)->default_value(o.uniqueness),
      "reject if the second-best cost is within this factor of the best (0 = off)")(
      "speckle-size", po::value(&o.speckle_size)->default_value(o.speckle_size),
      "drop measured regions smaller than this many pixels (0 = off)")(
      "no-interpolate", "keep holes (+inf) instead of filling them")("no-subpixel",
                                                                     "integer disparities only")(
      "threads", po::value(&o.threads)->default_value(o.threads), "worker threads (1..64)")(
      "confidence-threshold",
      po::value(&o.confidence_threshold)->default_value(o.confidence_threshold),
      "measured pixels with at least this confidence make the --confident mask (0..1)");
}

void apply_flags(const po::variables_map& vm, DisparityOptions& o) {
  if (vm.count("prefilter")) {
    const std::string p = vm["prefilter"].as<std::string>();
    if (p == "none") {
      o.prefilter = Prefilter::kNone;
    } else if (p == "xsobel") {
      o.prefilter = Prefilter::kXSobel;
    } else {
      throw OptionError("--prefilter = " + p + ": expected xsobel or none");
    }
  }
  if (vm.count("no-lr-check")) o.left_right_check = false;
  if (vm.count("no-interpolate")) o.interpolate = false;
  if (vm.count("no-subpixel")) o.subpixel = false;
}

int disparity_command(int argc, char** argv) {
  po::options_description desc("headloc disparity options");
  std::string left_path, right_path, rig_path, out, color, cloud, valid, measured, gt_path,
      confidence, confident;
  int repeat = 1;
  double gt_scale = 1;
  DisparityOptions o;
  desc.add_options()("help,h", "show this help")("left", po::value(&left_path)->required(),
                                                 "left image (8-bit grey or colour)")(
      "right", po::value(&right_path)->required(), "right image, same size and type")(
      "rig", po::value(&rig_path),
      "rig file: the pair is raw and is rectified first; without it "
      "the pair is taken as rectified")("out", po::value(&out)->required(),
                                        "disparity to write, PFM (float px, +inf invalid)")(
      "color", po::value(&color), "colour-mapped picture of the disparity (invalid = black)")(
      "valid", po::value(&valid), "mask PNG: 255 where the disparity was measured, 0 where filled")(
      "measured", po::value(&measured), "disparity before interpolation, PFM")(
      "confidence", po::value(&confidence), "per-pixel confidence 0..1 (cost margin), PFM")(
      "confident", po::value(&confident),
      "mask PNG: 255 where measured with confidence >= --confidence-threshold")(
      "cloud", po::value(&cloud), "coloured point cloud, binary PLY (needs --rig)")(
      "gt", po::value(&gt_path), "ground-truth disparity to score against (PNG/PGM/PFM)")(
      "gt-scale", po::value(&gt_scale)->default_value(1), "ground-truth divisor (Middlebury)")(
      "repeat", po::value(&repeat)->default_value(1),
      "compute K times and print the per-run time (ms: min, median)");
  add_disparity_options(desc, o);
  po::variables_map vm;
  if (!parse_command_line(argc, argv, desc, vm,
                          "headloc disparity --left L --right R [--rig RIG] --max-disparity N "
                          "--block B --out D.pfm [--color D.png] [--repeat K]"))
    return 0;
  apply_flags(vm, o);
  require_option(repeat >= 1 && repeat <= 10000, "--repeat", std::to_string(repeat), "1..10000");
  if (!cloud.empty() && rig_path.empty())
    throw OptionError("--cloud needs --rig: depth needs the focal length and baseline");

  cv::Mat left = load_image(left_path), right = load_image(right_path);
  if (left.channels() != right.channels())
    throw Error("--left " + left_path + " is " + describe(left) + " but --right " + right_path +
                " is " + describe(right) + ": both must be grey or both colour");
  require_same_shape(left, right, "disparity");
  std::optional<Rig> rig;
  if (!rig_path.empty()) {
    rig = read_rig(rig_path);
    require_image_size(*rig, left.size(), "--left " + left_path);
    const Rectifier rectifier(*rig);
    cv::Mat lr, rr;
    rectifier.rectify(left, right, lr, rr);
    left = lr;
    right = rr;
  }
  // Everything the run reads is checked before anything is written.
  cv::Mat gt;
  if (!gt_path.empty()) {
    gt = load_ground_truth(gt_path, gt_scale);
    if (gt.size() != left.size())
      throw Error("--gt " + gt_path + " is " + describe(gt) + ", the images are " + describe(left));
  }
  DisparityEngine engine(o);
  std::vector<double> times;
  const DisparityResult* result = nullptr;
  for (int i = 0; i < repeat; ++i) {
    result = &engine.compute(left, right);
    times.push_back(result->timing.total_ms);
  }
  write_pfm(out, result->disparity);
  if (!color.empty())
    save_image(color, colorize_disparity(result->disparity, static_cast<float>(o.max_disparity)));
  if (!valid.empty()) save_image(valid, result->valid);
  if (!measured.empty()) write_pfm(measured, result->measured);
  if (!confidence.empty()) write_pfm(confidence, result->confidence);
  if (!confident.empty()) save_image(confident, result->confident);
  if (!cloud.empty()) {
    const cv::Mat bgr = left.channels() == 3 ? left : cv::Mat();
    const size_t n = write_ply(cloud, points_from_disparity(*rig, result->disparity), bgr);
    std::cerr << "wrote " << n << " points to " << cloud << "\n";
  }
  std::cerr << std::fixed << std::setprecision(1) << "disparity " << left.cols << "x" << left.rows
            << ", " << o.max_disparity << " disparities, block " << o.block << ": measured "
            << 100 * result->measured_coverage << "%, confident "
            << 100 * result->confident_coverage << "%, coverage " << 100 * result->coverage
            << "%\n";
  if (repeat > 1 || vm.count("repeat")) {
    std::sort(times.begin(), times.end());
    std::cerr << std::setprecision(3) << "time per run (ms): min " << times.front() << ", median "
              << times[times.size() / 2] << " over " << repeat << " runs\n";
    const DisparityTiming& t = result->timing;
    std::cerr << "last run (ms): prefilter + interest " << t.interest_ms << ", SAD + checks "
              << t.cost_ms << ", speckle + mask " << t.refine_ms << ", confidence "
              << t.confidence_ms << ", interpolation " << t.interpolate_ms << "\n";
  }
  if (!gt_path.empty()) {
    std::cout << "dense:    " << score_disparity(result->disparity, gt) << "\n";
    std::cout << "measured: " << score_disparity(result->measured, gt) << "\n";
    std::cout << "confident: " << score_disparity(result->measured, result->confident, gt) << "\n";
  }
  return 0;
}

}  // namespace headloc::app
