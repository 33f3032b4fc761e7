// headloc eval-disparity: every scene of a Middlebury folder, headloc beside StereoBM and
// StereoSGBM in the same run; with --sparsification, bad-1px against coverage (headloc ranked by
// its confidence) and the choice of the default confidence threshold on the training scenes.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <limits>
#include <set>
#include <sstream>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/pfm.h"
#include "headloc/core/stats.h"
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
  return median(t);
}

// SGBM's uniqueness ratios (percent) of its sweep: its own ranking, for a curve beside ours.
const int kSgbmUniqueness[] = {0, 5, 10, 15, 20, 30, 40, 50};

struct SceneEval {
  std::string name;
  bool train = false;
  ConfidenceRanking ours;
  DisparityScore bm, sgbm;  // at their own valid pixels
  std::vector<DisparityScore> sgbm_sweep;
};

std::string cell(double share) { return std::isfinite(share) ? fixed(100 * share, 2) : "-"; }

// The lowest threshold (the most coverage) whose confident mask is at most as wrong as StereoBM's
// valid pixels on every training scene; *coverage_ratio: the lowest coverage / StereoBM's there.
float choose_threshold(const std::vector<SceneEval>& scenes, double* coverage_ratio) {
  constexpr int kSteps = 400;
  constexpr float kStep = 0.0025f;
  for (int i = 0; i <= kSteps; ++i) {
    const float t = kStep * static_cast<float>(i);
    bool ok = true;
    double ratio = std::numeric_limits<double>::infinity();
    for (const SceneEval& s : scenes) {
      if (!s.train) continue;
      const SparsificationPoint p = s.ours.at_threshold(t);
      ok = ok && std::isfinite(p.bad1) && p.bad1 <= s.bm.bad1_measured;
      ratio = std::min(ratio, p.coverage / s.bm.coverage);
    }
    if (ok) {
      *coverage_ratio = ratio;
      return t;
    }
  }
  *coverage_ratio = 0;
  return kStep * kSteps;
}

void print_sparsification(const std::vector<SceneEval>& scenes, float threshold) {
  std::cout << "\nbad-1px % of headloc's most confident k% of the known-GT pixels (- = fewer "
               "measured)\n\n| scene | split | measured % |";
  for (int k = 10; k <= 100; k += 10) std::cout << " " << k << "% |";
  std::cout << "\n|---|---|---|";
  for (int k = 10; k <= 100; k += 10) std::cout << "---|";
  std::cout << "\n";
  for (const SceneEval& s : scenes) {
    std::cout << "| " << s.name << " | " << (s.train ? "train" : "test") << " | "
              << cell(s.ours.measured_share()) << " |";
    for (int k = 10; k <= 100; k += 10)
      std::cout << " " << cell(s.ours.at_coverage(k / 100.0).bad1) << " |";
    std::cout << "\n";
  }
  std::cout << "\nAt the peers' coverage (their own valid pixels) and at the confidence threshold "
            << fixed(threshold, 4) << "\n\n| scene | split | StereoBM cov % | StereoBM bad-1 % | "
            << "headloc bad-1 % at BM cov | SGBM cov % | SGBM bad-1 % | headloc bad-1 % at SGBM "
               "cov | headloc confident cov % | headloc confident bad-1 % | dominates BM |\n"
            << "|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const SceneEval& s : scenes) {
    const SparsificationPoint at_bm = s.ours.at_coverage(s.bm.coverage);
    const SparsificationPoint at_sgbm = s.ours.at_coverage(s.sgbm.coverage);
    const SparsificationPoint mask = s.ours.at_threshold(threshold);
    const bool dominates = mask.coverage >= s.bm.coverage && mask.bad1 <= s.bm.bad1_measured;
    std::cout << "| " << s.name << " | " << (s.train ? "train" : "test") << " | "
              << cell(s.bm.coverage) << " | " << cell(s.bm.bad1_measured) << " | "
              << cell(at_bm.bad1) << " | " << cell(s.sgbm.coverage) << " | "
              << cell(s.sgbm.bad1_measured) << " | " << cell(at_sgbm.bad1) << " | "
              << cell(mask.coverage) << " | " << cell(mask.bad1) << " | "
              << (dominates ? "yes" : "no") << " |\n";
  }
}

// One panel: bad-1px (0..y_max) against coverage (0..100%).
void draw_panel(cv::Mat& img, cv::Rect area, const SceneEval& s, float threshold, double y_max) {
  const cv::Rect plot(area.x + 50, area.y + 28, area.width - 70, area.height - 70);
  const auto at = [&](double cov, double bad) {
    return cv::Point(plot.x + static_cast<int>(std::lround(cov * plot.width)),
                     plot.y + plot.height -
                         static_cast<int>(std::lround(std::min(bad, y_max) / y_max * plot.height)));
  };
  const cv::Scalar grid(225, 225, 225), black(0, 0, 0), blue(200, 90, 0), red(40, 40, 220),
      green(40, 150, 40);
  for (int i = 0; i <= 5; ++i) {
    const double c = i / 5.0, b = y_max * i / 5.0;
    cv::line(img, at(c, 0), at(c, y_max), grid, 1);
    cv::line(img, at(0, b), at(1, b), grid, 1);
    cv::putText(img, fixed(100 * c, 0), at(c, 0) + cv::Point(-10, 16), cv::FONT_HERSHEY_PLAIN, 0.9,
                black);
    cv::putText(img, fixed(100 * b, 0), at(0, b) + cv::Point(-28, 4), cv::FONT_HERSHEY_PLAIN, 0.9,
                black);
  }
  cv::rectangle(img, plot, black, 1);
  cv::putText(img, s.name + (s.train ? " (train)" : " (test)"), {area.x + 150, area.y + 18},
              cv::FONT_HERSHEY_SIMPLEX, 0.5, black, 1, cv::LINE_AA);
  cv::putText(img, "coverage % of known-GT pixels", {plot.x + 40, plot.y + plot.height + 34},
              cv::FONT_HERSHEY_PLAIN, 0.9, black);
  cv::putText(img, "bad-1px %", {area.x + 4, area.y + 18}, cv::FONT_HERSHEY_PLAIN, 0.9, black);
  std::vector<cv::Point> curve;
  for (int k = 1; k <= 100; ++k) {
    const SparsificationPoint p = s.ours.at_coverage(k / 100.0);
    if (std::isfinite(p.bad1)) curve.push_back(at(p.coverage, p.bad1));
  }
  cv::polylines(img, curve, false, blue, 2, cv::LINE_AA);
  std::vector<cv::Point> sweep;
  for (const DisparityScore& d : s.sgbm_sweep) sweep.push_back(at(d.coverage, d.bad1_measured));
  cv::polylines(img, sweep, false, green, 1, cv::LINE_AA);
  const SparsificationPoint mask = s.ours.at_threshold(threshold);
  cv::circle(img, at(mask.coverage, mask.bad1), 5, blue, cv::FILLED, cv::LINE_AA);
  const cv::Point bm = at(s.bm.coverage, s.bm.bad1_measured);
  cv::rectangle(img, bm - cv::Point(5, 5), bm + cv::Point(5, 5), red, cv::FILLED);
  cv::drawMarker(img, at(s.sgbm.coverage, s.sgbm.bad1_measured), green, cv::MARKER_TRIANGLE_UP, 12,
                 2);
}

void draw_plot(const std::vector<SceneEval>& scenes, float threshold, const std::string& path) {
  constexpr int kW = 420, kH = 300, kCols = 3, kLegend = 40;
  const int rows = (static_cast<int>(scenes.size()) + kCols - 1) / kCols;
  cv::Mat img(rows * kH + kLegend, kCols * kW, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t i = 0; i < scenes.size(); ++i) {
    const SceneEval& s = scenes[i];
    double top = 0;  // the largest plotted figure of the scene
    for (const double v : {s.bm.bad1_measured, s.sgbm.bad1_measured,
                           s.ours.at_coverage(s.ours.measured_share()).bad1})
      if (std::isfinite(v)) top = std::max(top, v);
    const double y_max = top < 0.04 ? 0.05 : top < 0.08 ? 0.1 : top < 0.12 ? 0.15 : 0.2;
    const int c = static_cast<int>(i) % kCols, r = static_cast<int>(i) / kCols;
    draw_panel(img, {c * kW, r * kH, kW, kH}, s, threshold, y_max);
  }
  const int y = rows * kH + 24;
  cv::line(img, {20, y - 4}, {50, y - 4}, cv::Scalar(200, 90, 0), 2);
  cv::circle(img, {35, y - 4}, 5, cv::Scalar(200, 90, 0), cv::FILLED);
  cv::putText(
      img,
      "headloc ranked by confidence (dot: confident mask at threshold " + fixed(threshold, 4) + ")",
      {58, y}, cv::FONT_HERSHEY_PLAIN, 1.0, {0, 0, 0});
  cv::rectangle(img, {680, y - 9}, {690, y + 1}, cv::Scalar(40, 40, 220), cv::FILLED);
  cv::putText(img, "StereoBM", {698, y}, cv::FONT_HERSHEY_PLAIN, 1.0, {0, 0, 0});
  cv::drawMarker(img, {800, y - 4}, cv::Scalar(40, 150, 40), cv::MARKER_TRIANGLE_UP, 12, 2);
  cv::putText(img, "SGBM (line: uniqueness 0..50)", {812, y}, cv::FONT_HERSHEY_PLAIN, 1.0,
              {0, 0, 0});
  save_image(path, img);
}

std::set<std::string> split_names(const std::string& list) {
  std::set<std::string> out;
  std::stringstream in(list);
  std::string name;
  while (std::getline(in, name, ',')) out.insert(name);
  return out;
}

}  // namespace

int eval_disparity_command(int argc, char** argv) {
  po::options_description desc("headloc eval-disparity options");
  std::string data = "data/middlebury", out_dir, plot, train = "tsukuba,cones,reindeer";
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
      "threads", po::value(&o.threads)->default_value(o.threads), "worker threads")(
      "confidence-threshold",
      po::value(&o.confidence_threshold)->default_value(o.confidence_threshold),
      "threshold of the confident mask reported in the sparsification tables")(
      "sparsification", "also print bad-1px against coverage and choose a confidence threshold")(
      "train", po::value(&train)->default_value(train),
      "comma-separated scenes the threshold is chosen on (the others are reported as test)")(
      "plot", po::value(&plot),
      "write the sparsification curves as a PNG (implies "
      "--sparsification)");
  po::variables_map vm;
  if (!parse_command_line(argc, argv, desc, vm,
                          "headloc eval-disparity [--data DIR] [--out-dir DIR] [--runs K] "
                          "[--sparsification] [--train A,B] [--plot P.png]"))
    return 0;
  require_option(runs >= 1 && runs <= 100, "--runs", std::to_string(runs), "1..100");
  o.validate();
  const bool sparsification = vm.count("sparsification") || !plot.empty();
  if (!out_dir.empty()) std::filesystem::create_directories(out_dir);
  const std::vector<StereoScene> scenes = read_scene_list(data);
  const std::set<std::string> train_names = split_names(train);
  for (const std::string& n : train_names)
    if (std::none_of(scenes.begin(), scenes.end(),
                     [&](const StereoScene& s) { return s.name == n; }))
      throw OptionError("--train " + train + ": scene '" + n + "' is not in " + data +
                        "/scenes.csv");
  std::vector<SceneEval> evals;
  std::cout << "| scene | size | N | method | bad 1px % | bad 2px % | coverage % | "
               "bad 1px of measured % | time ms |\n|---|---|---|---|---|---|---|---|---|\n";
  for (const StereoScene& s : scenes) {
    const cv::Mat left = load_image(s.left, ImageMode::kGray);
    const cv::Mat right = load_image(s.right, ImageMode::kGray);
    const cv::Mat gt = load_ground_truth(s.gt, s.gt_scale);
    DisparityOptions so = o;
    so.max_disparity = s.max_disparity;
    DisparityEngine engine(so);
    cv::Mat dense, measured, confidence, bm, sgbm;
    const double t_ours = median_ms(runs, [&] {
      const DisparityResult& r = engine.compute(left, right);
      dense = r.disparity;
      measured = r.measured;
      confidence = r.confidence;
    });
    dense = dense.clone();
    measured = measured.clone();
    confidence = confidence.clone();
    const double t_bm =
        median_ms(runs, [&] { bm = opencv_bm_disparity(left, right, s.max_disparity, o.block); });
    const double t_sgbm =
        median_ms(runs, [&] { sgbm = opencv_sgbm_disparity(left, right, s.max_disparity); });
    const auto row = [&](const char* method, const cv::Mat& d, double ms) {
      const DisparityScore sc = score_disparity(d, gt);
      std::cout << "| " << s.name << " | " << left.cols << "x" << left.rows << " | "
                << s.max_disparity << " | " << method << " | " << fixed(100 * sc.bad1, 2) << " | "
                << fixed(100 * sc.bad2, 2) << " | " << fixed(100 * sc.coverage, 2) << " | "
                << fixed(100 * sc.bad1_measured, 2) << " | " << fixed(ms, 2) << " |\n";
      if (!out_dir.empty()) {
        const std::string stem = out_dir + "/" + s.name + "_" + method;
        write_pfm(stem + ".pfm", d);
        save_image(stem + ".png", colorize_disparity(d, static_cast<float>(s.max_disparity)));
      }
      return sc;
    };
    row("headloc", dense, t_ours);
    row("headloc-measured", measured, t_ours);
    SceneEval e{s.name,
                train_names.count(s.name) > 0,
                ConfidenceRanking(measured, confidence, gt),
                row("StereoBM", bm, t_bm),
                row("StereoSGBM", sgbm, t_sgbm),
                {}};
    std::cout.flush();
    if (!sparsification) continue;
    for (const int u : kSgbmUniqueness)
      e.sgbm_sweep.push_back(
          score_disparity(opencv_sgbm_disparity(left, right, s.max_disparity, u), gt));
    evals.push_back(std::move(e));
  }
  if (!sparsification) return 0;
  double ratio = 0;
  const float chosen = choose_threshold(evals, &ratio);
  std::cout << "\nconfidence threshold chosen on " << train << " (the lowest whose mask is at most "
            << "as wrong as StereoBM's on each): " << fixed(chosen, 4) << " (lowest coverage there "
            << fixed(ratio, 3)
            << "x StereoBM's); reported below: " << fixed(o.confidence_threshold, 4)
            << " (--confidence-threshold; library default " << fixed(kDefaultConfidenceThreshold, 4)
            << ")\n";
  print_sparsification(evals, o.confidence_threshold);
  if (!plot.empty()) {
    draw_plot(evals, o.confidence_threshold, plot);
    std::cout << "\nwrote " << plot << "\n";
  }
  return 0;
}

}  // namespace headloc::app
