// headloc eval-disparity: every scene of a Middlebury folder, headloc beside StereoBM and
// StereoSGBM in the same run.
#include <algorithm>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <sstream>
#include <vector>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/image_io.h"
#include "headloc/core/pfm.h"
#include "headloc/core/timer.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/disparity_image.h"
#include "headloc/stereo/evaluation.h"

namespace headloc::app {

void add_disparity_options(po::options_description& desc, DisparityOptions& o);
void apply_flags(const po::variables_map& vm, DisparityOptions& o);

namespace {

template <typename Fn>
double median_ms(int runs, Fn&& fn) {
  std::vector<double> t;
  for (int i = 0; i < runs; ++i) {
    Stopwatch w;
    fn();
    t.push_back(w.elapsed_ms());
  }
  std::sort(t.begin(), t.end());
  return t[t.size() / 2];
}

}  // namespace

int eval_disparity_command(int argc, char** argv) {
  po::options_description desc("headloc eval-disparity options");
  std::string data = "data/middlebury", out_dir;
  int runs = 3;
  DisparityOptions o;
  desc.add_options()("help,h", "show this help")("data", po::value(&data)->default_value(data),
                                                 "folder with scenes.csv and one folder per scene")(
      "out-dir", po::value(&out_dir), "write each method's disparity (PFM) and picture (PNG) here")(
      "runs", po::value(&runs)->default_value(runs), "timed runs per method and scene (median)")(
      "block", po::value(&o.block)->default_value(o.block), "SAD window side B for headloc and BM")(
      "interest-k", po::value(&o.interest_k)->default_value(o.interest_k), "interest operator k")(
      "interest-threshold", po::value(&o.interest_threshold)->default_value(o.interest_threshold),
      "interest operator t (0 = off)")(
      "uniqueness", po::value(&o.uniqueness)->default_value(o.uniqueness), "uniqueness factor")(
      "threads", po::value(&o.threads)->default_value(o.threads), "worker threads");
  po::variables_map vm;
  if (!parse_command_line(argc, argv, desc, vm,
                          "headloc eval-disparity [--data DIR] [--out-dir DIR] [--runs K]"))
    return 0;
  require_option(runs >= 1 && runs <= 100, "--runs", std::to_string(runs), "1..100");
  if (!out_dir.empty()) std::filesystem::create_directories(out_dir);
  const std::vector<StereoScene> scenes = read_scene_list(data);
  std::cout << "| scene | size | N | method | bad 1px % | bad 2px % | coverage % | "
               "bad 1px of measured % | time ms |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const StereoScene& s : scenes) {
    const cv::Mat left = load_image(s.left, ImageMode::kGray);
    const cv::Mat right = load_image(s.right, ImageMode::kGray);
    const cv::Mat gt = load_ground_truth(s.gt, s.gt_scale);
    DisparityOptions so = o;
    so.max_disparity = s.max_disparity;
    DisparityEngine engine(so);
    cv::Mat dense, measured, bm, sgbm;
    const double t_ours = median_ms(runs, [&] {
      const DisparityResult& r = engine.compute(left, right);
      dense = r.disparity;
      measured = r.measured;
    });
    dense = dense.clone();
    measured = measured.clone();
    const double t_bm =
        median_ms(runs, [&] { bm = opencv_bm_disparity(left, right, s.max_disparity, o.block); });
    const double t_sgbm =
        median_ms(runs, [&] { sgbm = opencv_sgbm_disparity(left, right, s.max_disparity); });
    const auto row = [&](const char* method, const cv::Mat& d, double ms) {
      const DisparityScore sc = score_disparity(d, gt);
      std::cout << std::fixed << std::setprecision(2) << "| " << s.name << " | " << left.cols << "x"
                << left.rows << " | " << s.max_disparity << " | " << method << " | "
                << 100 * sc.bad1 << " | " << 100 * sc.bad2 << " | " << 100 * sc.coverage << " | "
                << 100 * sc.bad1_measured << " | " << std::setprecision(2) << ms << " |\n";
      if (!out_dir.empty()) {
        const std::string stem = out_dir + "/" + s.name + "_" + method;
        write_pfm(stem + ".pfm", d);
        save_image(stem + ".png", colorize_disparity(d, static_cast<float>(s.max_disparity)));
      }
    };
    row("headloc", dense, t_ours);
    row("headloc-measured", measured, t_ours);
    row("StereoBM", bm, t_bm);
    row("StereoSGBM", sgbm, t_sgbm);
    std::cout.flush();
  }
  return 0;
}

}  // namespace headloc::app
