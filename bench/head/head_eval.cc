// Evaluation of head localization on rendered scenes (lib/testing): detection rate with the 3D
// centre within 10 cm, false heads per frame, posters rejected, centre errors and stage timings.
//
//   head_eval [--scenes N] [--first-seed S] [--skin-model MODEL] [--truth-disparity]
//             [--haar CASCADE.xml] [--no-verify] [--no-geometry] [--overlays DIR]
//             [--depth-shape] [--skin-dilation PX] [--stride N] [--threshold S] [--t T]
//             [--features CSV] [--write-scene DIR] [--no-photometric] [--verbose]
//             [--min-below-fill F] [--max-level-share S]
//   head_eval --workcell [--domain train|test|both] [--scenes N] [--first-seed S]
//             [--skin-model MODEL] [--threshold S] [--write-scenes DIR]
//             [--hand-cuts | --verifier MODEL.yml] [--verifier-threshold P]
//             [--max-disparity N|auto] [--losses] [--centre-front-window M]
//             [--border-centre] [--place NAME] [--head-depth MIN:MAX]
//             [--sensor-effects none|realistic|realistic-exact-rig]
//     The domain-split evaluation (issue 11): mesh heads in workcell scenes of the TRAIN and TEST
//     domains (lib/testing/workcell_scene.h), the monitor's configuration (workcell defaults, one
//     head per person off), one table per family (mounting, lighting, place, pose, distance,
//     facing, child, headwear). The locator decides with the shipped verifier
//     (models/head_verifier.yml, compiled in) unless --hand-cuts (the reference path) or
//     --verifier names another model file. --max-disparity: the engine's range (the workcell
//     preset's 64 when not given, the monitor's); auto: each scene's from its rig as `headloc
//     locate` sizes it (max_disparity_for_rig, nearest head 0.8 m). --losses adds, per family,
//     the stage where each missed head was lost (no window, below the search threshold, centre
//     off, suppressed, verifier, inside), from two measure-only runs of each frame, and what the
//     false heads lie on; HEAD_EVAL_DUMP=1 also prints each visible head's stage, seed and best
//     candidate's features to stderr. --centre-front-window M sets centre_front_window_m,
//     --border-centre turns HeadLocatorOptions::border_centre on (off in the preset).
//     --place NAME (open, wall, shelf, machine-top, hidden, border, and the TRAIN-only pillar,
//     beam and clutter of workcell_scene.h) draws every person of the
//     domain at that place only, --head-depth MIN:MAX the heads' distance range (default
//     0.9:4.5): a development set, e.g. `--domain train --place border --head-depth 0.7:2
//     --first-seed 9000` (TRAIN's faces, textures, mountings and lighting; without the two
//     options the domains render as before). --sensor-effects realistic passes every rendered
//     pair through realistic_sensor_effects(scene seed) (lib/testing sensor_effects.h: webcam
//     lens rectified with a slightly wrong rig, gain, white balance, vignetting, blur, rolling
//     shutter, noise, Bayer, JPEG) before the disparity; realistic-exact-rig the same with the
//     rig's rotation error and row offset at 0; only-lens|cameras|motion|noise|bayer|jpeg one
//     part of the same draw alone (the lens with the exact rig). Every --workcell mode takes
//     --block B and --disparity-presmooth SIGMA (DisparityOptions::block and presmooth_sigma,
//     else the preset's) and --presmooth SIGMA (an experiment: both colour views blurred before
//     everything, the skin model included).
//   head_eval --workcell --disparity-study [--scenes N] [--first-seed S] [--domain train|test]
//             [--sensor-effects ...]
//     The disparity engine's variants (block, presmoothing, speckle filter, left-right check,
//     prefilter) on the visible heads' pixels: the share measured and confident, and bad-1px among
//     them against the true disparity. No head is located.
//   head_eval --workcell --train-verifier --out MODEL.yml [--scenes N] [--validation-scenes M]
//             [--first-seed S] [--skin-model MODEL] [--target-false-heads F]
//             [--check-scenes C] [--check-first-seed S2] [--max-disparity N|auto]
//             [--verifier-features 21] [--exclude-features NAME,NAME,...]
//             [--variant FILE:N[:NAME,...]]... [--family-holdout]
//             [--train-mix KIND:SHARE,...] [--train-sensor-effects S]
//     Trains the head verifier (lib/head/include/headloc/head/head_verifier.h) on TRAIN-domain
//     scenes only: the regression on seeds S..S+N-1, Platt scaling and the threshold (at most F
//     false heads per frame, 0.02 by default) on seeds S+N..S+N+M-1, then the threshold check on
//     seeds S2..S2+C-1. Defaults: N 600, M 300, S 7000, C 200, S2 8000 (disjoint from the
//     evaluation's 5000..), the shipped skin_default.yml, the preset's 64 disparities (auto: every
//     frame of the fit, the validation and the check measured with its rig's range). The same
//     arguments write the same bytes. --verifier-features 21: a format 1 model (the 21 scalar
//     features; default all 81); --exclude-features: features the model may not use (weight 0,
//     no tree split). --variant FILE:N[:NAME,...] trains one more model (N features, 0 = all,
//     without NAMEs) on the same measured frames. --family-holdout prints, per model, the
//     leave-one-family-out figures (each TRAIN lighting and mounting held out in turn).
//     --train-mix border:B,near:N,pillar:P,beam:Q,clutter:C (any of them) draws a share B of the
//     fit and validation scenes (by a hash of the seed) with every person at the border place, a
//     share N with heads 0.7-2 m away, P, Q and C with every person at the TRAIN-only pillar,
//     beam or clutter place (TRAIN's families all the same; the threshold check scenes are not
//     mixed). --train-sensor-effects S passes a share S of the fit and validation scenes (by a
//     hash of the seed) through realistic_sensor_effects(seed) (webcam strength, the rig's
//     calibration error included; S:exact-rig without it); the threshold check scenes stay ideal.
//   head_eval --workcell --recheck-verifier IN.yml --out OUT.yml [--max-disparity N|auto]
//             [--check-scenes C] [--check-first-seed S2] [--target-false-heads F]
//     The threshold check of IN repeated at another range: OUT is IN with the threshold raised
//     until the budget holds on the check scenes at that range too (TRAIN only). IN and OUT may
//     be comma-separated lists of as many files (one measurement of the check scenes for all).
//   head_eval --workcell --band-thresholds IN.yml --out OUT.yml[,OUT2.yml...]
//             [--bands E,E,...[/E,...]] [--max-disparity N|auto] [--dev-scenes D]
//             [--scenes N] [--validation-scenes M] [--first-seed S] [--check-scenes C]
//             [--check-first-seed S2] [--target-false-heads F]
//     Distance-banded thresholds for IN's model (trees and calibration unchanged; TRAIN only):
//     the validation frames of --train-verifier (seeds S+N..S+N+M-1, the floor repeats) measured,
//     the budget allocated greedily over the bands (upper depths E, m; default 1.5,2.5,3.5; one
//     set per output, sets separated by '/'), then raised per band on the check scenes at this
//     run's range and at the preset's 64. Prints the replays per band on every set and on the
//     near and border development sets (seeds 9000.., D scenes each, default 60; 0: none).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <limits>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/rig.h"
#include "headloc/core/stats.h"
#include "headloc/core/timer.h"
#include "headloc/head/head_locator.h"
#include "headloc/head/head_verifier.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/skin/skin_model.h"
#include "headloc/stereo/disparity.h"
#include "headloc/stereo/evaluation.h"
#include "headloc/testing/head_truth.h"
#include "headloc/testing/sensor_effects.h"
#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"

namespace {

double pct(const std::vector<double>& v, double q) {
  return headloc::percentile(v, q, headloc::Percentile::kNearestRank);
}

}  // namespace

int workcell_eval(int argc, char** argv);  // --workcell: the domain-split evaluation (below)

int main(int argc, char** argv) {
  using namespace headloc;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--workcell") == 0) return workcell_eval(argc, argv);
  }
  int scenes = 100;
  std::uint64_t first_seed = 1000;
  std::string skin_model, haar, overlays, features_path, write_scene;
  bool truth_disparity = false, verify = true, geometry = true, depth_shape = false;
  double threshold = -2, t_weight = -1, min_below_fill = -1, max_level_share = -1;
  int stride = 2;
  double skin_dilation = -1;
  bool verbose = false, few_false = false, use_right = true;
  std::array<int, 10> false_kinds{};
  std::array<int, 3> band_total{}, band_found{};
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "head_eval: " << a << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--scenes")
      scenes = std::stoi(next());
    else if (a == "--first-seed")
      first_seed = std::stoull(next());
    else if (a == "--skin-model")
      skin_model = next();
    else if (a == "--haar")
      haar = next();
    else if (a == "--overlays")
      overlays = next();
    else if (a == "--truth-disparity")
      truth_disparity = true;
    else if (a == "--no-verify")
      verify = false;
    else if (a == "--no-geometry")
      geometry = false;
    else if (a == "--skin-dilation")
      skin_dilation = std::stod(next());
    else if (a == "--depth-shape")
      depth_shape = true;
    else if (a == "--features")
      features_path = next();
    else if (a == "--write-scene")
      write_scene = next();
    else if (a == "--few-false-heads")
      few_false = true;
    else if (a == "--no-photometric")
      use_right = false;
    else if (a == "--verbose")
      verbose = true;
    else if (a == "--stride")
      stride = std::stoi(next());
    else if (a == "--threshold")
      threshold = std::stod(next());
    else if (a == "--min-below-fill")
      min_below_fill = std::stod(next());
    else if (a == "--max-level-share")
      max_level_share = std::stod(next());
    else if (a == "--t")
      t_weight = std::stod(next());
    else {
      std::cerr << "head_eval: unknown option " << a << "\n";
      return 2;
    }
  }
  try {
    const SyntheticTextures tex =
        load_synthetic_textures(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces");
    RandomSceneOptions ro;
    ro.min_posters = 1;
    LocatePipelineOptions po = LocatePipelineOptions::workcell_defaults();
    if (few_false) po.head = HeadLocatorOptions::few_false_heads();
    po.head.verify = verify;
    po.head.use_geometry = geometry;
    po.head.haar_cascade = haar;
    po.head.skin_filtered_shape = !depth_shape;
    po.head.search_stride = stride;
    if (skin_dilation >= 0) po.head.skin_filter_dilation_px = skin_dilation;
    po.head.keep_rejected = !features_path.empty() || verbose;
    std::ofstream features;
    if (!features_path.empty()) {
      features.open(features_path);
      features << "seed,truth,kind,z,score,c,p,relief,relief_t,relief_block,relief_block_t,width_"
                  "ratio,side_fill,above_fill,below_fill,level_share,height,"
                  "rejected_by\n";
    }
    if (threshold > -2) po.head.score_threshold = threshold;
    if (t_weight >= 0) po.head.t = t_weight;
    if (min_below_fill >= 0) po.head.min_below_fill = min_below_fill;
    if (max_level_share >= 0) po.head.max_level_share = max_level_share;
    DisparityEngine engine(po.disparity);
    const SkinClassifier skin = skin_model.empty()
                                    ? SkinClassifier::rule_based(po.skin)
                                    : SkinClassifier(read_skin_model(skin_model), po.skin);
    HeadMatchResult total, total_cand;
    std::vector<double> t_disp, t_skin, t_head, t_search, t_render;
    long long windows = 0, in_geometry = 0, scored = 0;
    HeadRejections rej;
    std::unique_ptr<HeadLocator> locator;
    for (int k = 0; k < scenes; ++k) {
      const std::uint64_t seed = first_seed + static_cast<std::uint64_t>(k);
      const SyntheticScene scene = render_scene(random_scene_options(ro, seed, tex), tex);
      t_render.push_back(scene.render_ms);
      if (!write_scene.empty()) {
        // The pair, its rig (with the floor) and the true head centres, for `headloc locate`.
        const std::filesystem::path dir = std::filesystem::path(write_scene) / std::to_string(seed);
        std::filesystem::create_directories(dir);
        save_image(dir / "left.png", scene.left);
        save_image(dir / "right.png", scene.right);
        write_rig(scene.rig, dir / "rig.yml");
        std::ofstream truth(dir / "truth.csv");
        truth << "person,x,y,z,box_left,box_top,box_width,box_height,visible_fraction\n";
        for (const SyntheticHead& h : scene.heads) {
          truth << h.person << "," << h.center_left[0] << "," << h.center_left[1] << ","
                << h.center_left[2] << "," << h.box_left.x << "," << h.box_left.y << ","
                << h.box_left.width << "," << h.box_left.height << "," << h.visible_fraction
                << "\n";
        }
      }
      if (!locator)
        locator = std::make_unique<HeadLocator>(scene.rig, head_options_for(po.head, po.disparity));
      Stopwatch w;
      cv::Mat disparity =
          truth_disparity ? scene.disparity : engine.compute(scene.left, scene.right).disparity;
      t_disp.push_back(w.elapsed_ms());
      w.restart();
      cv::Mat mask;
      skin.classify(scene.left, mask);
      t_skin.push_back(w.elapsed_ms());
      const HeadLocatorResult r =
          locator->locate(scene.left, disparity, mask, use_right ? scene.right : cv::Mat());
      t_head.push_back(r.timing.total_ms);
      t_search.push_back(r.timing.search_ms);
      windows += r.windows_total;
      in_geometry += r.windows_in_geometry;
      scored += r.windows_scored;
      rej.flat += r.rejections.flat;
      rej.score += r.rejections.score;
      rej.too_deep += r.rejections.too_deep;
      rej.size += r.rejections.size;
      rej.on_surface += r.rejections.on_surface;
      rej.inside += r.rejections.inside;
      rej.below += r.rejections.below;
      rej.no_body += r.rejections.no_body;
      rej.level += r.rejections.level;
      rej.covered += r.rejections.covered;
      rej.height += r.rejections.height;
      rej.haar += r.rejections.haar;
      rej.no_depth += r.rejections.no_depth;
      std::vector<cv::Vec3d> centers;
      std::vector<cv::Rect> boxes;
      for (const HeadDetection& h : r.heads) {
        centers.push_back(h.center_left);
        boxes.push_back(h.box);
      }
      const HeadMatchResult m = match_heads(scene, centers, boxes);
      // Recall by true depth band (1-2, 2-3, 3-4.5 m).
      for (size_t t = 0; t < scene.heads.size(); ++t) {
        const SyntheticHead& h = scene.heads[t];
        if (!h.in_image || h.visible_fraction < 0.5) continue;
        const size_t band = h.center_left[2] < 2.0 ? 0 : (h.center_left[2] < 3.0 ? 1 : 2);
        ++band_total[band];
        for (int d : m.truth_of_detection) band_found[band] += d == static_cast<int>(t) ? 1 : 0;
      }
      if (features.is_open()) {
        std::vector<HeadDetection> all = r.heads;
        all.insert(all.end(), r.rejected.begin(), r.rejected.end());
        for (const HeadDetection& h : all) {
          bool truth = false;
          for (const SyntheticHead& t : scene.heads) {
            truth = truth || cv::norm(t.center_left - h.center_left) <= 0.1;
          }
          const cv::Point c(std::clamp(h.box.x + h.box.width / 2, 0, scene.labels.cols - 1),
                            std::clamp(h.box.y + h.box.height / 2, 0, scene.labels.rows - 1));
          features << seed << "," << truth << ","
                   << static_cast<int>(label_kind(scene.labels.at<std::uint16_t>(c))) << ","
                   << h.center_left[2] << "," << h.score << "," << h.correlation << ","
                   << h.skin_share << "," << h.relief_m << "," << h.relief_t << ","
                   << h.relief_block_m << "," << h.relief_block_t << "," << h.width_ratio << ","
                   << h.side_fill << "," << h.above_fill << "," << h.below_fill << ","
                   << h.level_share << "," << h.height_m << ","
                   << (h.rejected_by[0] ? h.rejected_by : "accepted") << "\n";
        }
      }
      for (size_t i = 0; i < r.heads.size(); ++i) {
        if (m.truth_of_detection[i] >= 0) continue;
        const cv::Rect& b = r.heads[i].box;
        const cv::Point c(std::clamp(b.x + b.width / 2, 0, scene.labels.cols - 1),
                          std::clamp(b.y + b.height / 2, 0, scene.labels.rows - 1));
        const int kind = static_cast<int>(label_kind(scene.labels.at<std::uint16_t>(c)));
        ++false_kinds[static_cast<size_t>(std::clamp(kind, 0, 9))];
        if (verbose) {
          // The nearest true head in floor terms: a body under its own head, or a person whose
          // head was missed?
          const cv::Vec4d fl = scene.rig.floor_plane.value_or(cv::Vec4d(0, -1, 0, 0));
          const cv::Vec3d n(fl[0], fl[1], fl[2]);
          const cv::Vec3d p = r.heads[i].center_left;
          double best = 1e9, dh = 0;
          int best_t = -1;
          for (size_t t = 0; t < scene.heads.size(); ++t) {
            const cv::Vec3d q = scene.heads[t].center_left;
            const cv::Vec3d d = p - q;
            const double along = d.dot(n);
            const double horiz = cv::norm(d - along * n);
            if (horiz < best) {
              best = horiz;
              dh = along;
              best_t = static_cast<int>(t);
            }
          }
          bool truth_found = false;
          for (int d : m.truth_of_detection) truth_found = truth_found || d == best_t;
          std::cout << "   false on kind " << kind << ": " << r.heads[i] << " nearest head floor "
                    << best << " m, height diff " << dh << " m, that head found " << truth_found
                    << "\n";
        }
      }
      if (verbose) {
        // Each missed visible head: the nearest candidate that verification rejected, and why.
        for (size_t t = 0; t < scene.heads.size(); ++t) {
          const SyntheticHead& h = scene.heads[t];
          if (!h.in_image || h.visible_fraction < 0.5) continue;
          bool found = false;
          for (int d : m.truth_of_detection) found = found || d == static_cast<int>(t);
          if (found) continue;
          double best = 1e9;
          const HeadDetection* near = nullptr;
          for (const HeadDetection& c : r.rejected) {
            const double e = cv::norm(c.center_left - h.center_left);
            if (e < best) best = e, near = &c;
          }
          for (const HeadDetection& c : r.heads) {
            const double e = cv::norm(c.center_left - h.center_left);
            if (e < best) best = e, near = &c;
          }
          std::cout << "   missed z " << h.center_left[2] << " visible " << h.visible_fraction
                    << ": nearest " << best << " m ";
          if (near)
            std::cout << (near->rejected_by[0] ? near->rejected_by : "accepted") << " " << *near;
          std::cout << "\n";
        }
      }
      total += m;
      std::vector<cv::Vec3d> cc;
      std::vector<cv::Rect> cb;
      for (const HeadDetection& h : r.candidates) {
        cc.push_back(h.center_left);
        cb.push_back(h.box);
      }
      // Candidates' centres are slice centres: judge them by box overlap instead (0.3 m).
      total_cand += match_heads(scene, cc, cb, {0.3, 0.5});
      if (!overlays.empty() && (m.found < m.truth_heads || m.false_heads > 0)) {
        std::filesystem::create_directories(overlays);
        cv::Mat tinted = scene.left.clone();
        tinted.setTo(cv::Scalar(0, 0, 255), mask);
        cv::addWeighted(scene.left, 0.6, tinted, 0.4, 0, tinted);
        for (const HeadDetection& h : r.candidates) cv::rectangle(tinted, h.box, {255, 128, 0}, 1);
        cv::Mat img = draw_heads(tinted, r.heads);
        for (const SyntheticHead& h : scene.heads) cv::rectangle(img, h.box_left, {255, 0, 255}, 1);
        save_image(std::filesystem::path(overlays) / ("scene" + std::to_string(seed) + ".png"),
                   img);
        std::cout << "seed " << seed << ": found " << m.found << "/" << m.truth_heads << ", false "
                  << m.false_heads << "\n";
        for (const HeadDetection& h : r.heads) std::cout << "   det " << h << "\n";
        for (const SyntheticHead& h : scene.heads) {
          // Skin share and in-depth share inside the true head box.
          const cv::Rect b = h.box_left & cv::Rect(0, 0, mask.cols, mask.rows);
          const double fb = scene.rig.focal_px() * scene.rig.baseline_m();
          int sk = 0, dep = 0, both = 0;
          for (int v = b.y; v < b.br().y; ++v) {
            for (int u = b.x; u < b.br().x; ++u) {
              const bool is_skin = mask.at<std::uint8_t>(v, u) != 0;
              const float d = disparity.at<float>(v, u);
              const bool in =
                  std::isfinite(d) && d > 0 &&
                  std::abs(fb / static_cast<double>(d) - (h.center_left[2] - 0.07)) < 0.2;
              sk += is_skin;
              dep += in;
              both += is_skin && in;
            }
          }
          const double a = std::max(1, b.area());
          std::cout << "   truth " << h << " skin " << sk / a << " in-depth " << dep / a << " both "
                    << both / a << "\n";
        }
      }
    }
    std::cout << "scenes " << scenes << " (seeds " << first_seed << ".." << first_seed + scenes - 1
              << "), disparity " << (truth_disparity ? "ground truth" : "SAD engine") << ", skin "
              << (skin_model.empty() ? "rule" : skin_model) << ", verify " << verify
              << ", geometry " << geometry << ", haar " << (haar.empty() ? "off" : "on") << "\n";
    std::cout << "visible heads " << total.truth_heads << ", found within 10 cm " << total.found
              << " (" << 100.0 * total.found / std::max(1, total.truth_heads) << "%)\n";
    std::cout << "false heads " << total.false_heads << " ("
              << static_cast<double>(total.false_heads) / scenes << " per frame), on posters "
              << total.poster_hits << " of " << total.posters_visible << " visible posters\n";
    std::cout << "before verification (NMS only, 30 cm): found " << total_cand.found << " ("
              << 100.0 * total_cand.found / std::max(1, total_cand.truth_heads) << "%), false "
              << static_cast<double>(total_cand.false_heads) / scenes << " per frame, on posters "
              << total_cand.poster_hits << "\n";
    std::cout << "false heads by what their box centre shows (1 floor 2 wall 3 box 4 poster 5 head "
                 "6 neck 7 body 8 hand):";
    for (size_t k = 0; k < false_kinds.size(); ++k) std::cout << " " << k << ":" << false_kinds[k];
    std::cout << "\n";
    std::cout << "found by depth: 1-2 m " << band_found[0] << "/" << band_total[0] << ", 2-3 m "
              << band_found[1] << "/" << band_total[1] << ", 3-4.5 m " << band_found[2] << "/"
              << band_total[2] << "\n";
    std::cout << "centre error median " << median(total.center_errors_m) * 100 << " cm, p90 "
              << pct(total.center_errors_m, 0.9) * 100 << " cm\n";
    std::cout << "rejections: score " << rej.score << ", flat " << rej.flat << ", too deep "
              << rej.too_deep << ", size " << rej.size << ", on surface " << rej.on_surface
              << ", inside " << rej.inside << ", below a head " << rej.below << ", no body "
              << rej.no_body << ", beside a level surface " << rej.level << ", covered "
              << rej.covered << ", height " << rej.height << ", haar " << rej.haar << ", no depth "
              << rej.no_depth << "\n";
    std::cout << "windows: total " << windows << ", in geometry " << in_geometry << " ("
              << 100.0 * static_cast<double>(in_geometry) /
                     static_cast<double>(std::max(1LL, windows))
              << "%), scored " << scored << "\n";
    std::cout << "median ms: render " << median(t_render) << ", disparity " << median(t_disp)
              << ", skin " << median(t_skin) << ", heads " << median(t_head) << " (search "
              << median(t_search) << ")\n";
  } catch (const headloc::Error& e) {
    std::cerr << "head_eval: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}

// ---- --workcell: the domain-split evaluation ---------------------------------------------------
namespace {

using namespace headloc;

// Counts for one row of the table.
struct Tally {
  double skin_share = 0;  // sum over heads of the share of their visible pixels called skin
  int frames = 0, heads = 0, found = 0, found_25 = 0, near = 0, near_found = 0, false_heads = 0,
      posters = 0, poster_hits = 0;
};

// Which sensor effects a pair gets (--sensor-effects, --train-sensor-effects).
struct EffectsChoice {
  bool on = false;
  bool exact_rig = false;  // the rig's rotation error and row offset at 0
  std::string only;        // one part of the draw alone: lens, cameras, motion, noise, bayer, jpeg
};

struct WorkcellArgs {
  std::vector<WorkcellDomain> domains{WorkcellDomain::kTrain, WorkcellDomain::kTest};
  int scenes = 40;
  std::uint64_t first_seed = 5000;
  // The deployed monitor's model (deploy/cell.example.yml: skin_default.yml).
  std::string skin_model = std::string(HEADLOC_SOURCE_DIR) + "/models/skin_default.yml";
  double threshold = -2;
  std::string write_scenes;
  bool hand_cuts = false;
  std::string verifier;            // a model file instead of the shipped one
  double verifier_threshold = -1;  // < 0: the model's
  bool train = false;              // --train-verifier
  std::string recheck;             // --recheck-verifier IN
  std::string out;                 // its model file
  int validation_scenes = 300;
  // The threshold check: TRAIN scenes of their own (rig floor), on which the threshold is raised
  // until the budget holds there too (0: no check).
  int check_scenes = 200;
  std::uint64_t check_first_seed = 8000;
  double target_false_heads = 0.02;
  // --max-disparity N | auto: the engine's range (the workcell preset's 64 when not given); auto:
  // per scene, max_disparity_for_rig(rig, 0.8): f B / 0.8 m rounded up to 16 (a head as near as
  // 0.8 m is measured), at most 256 and below the width, as `headloc locate --max-disparity auto`.
  int max_disparity = 0;
  bool auto_disparity = false;
  bool seed_given = false, scenes_given = false;
  // --losses: where each missed visible head was lost (search, verifier, suppression), from two
  // more measure-only runs per frame (the configuration's search thresholds and 0.20).
  bool losses = false;
  double centre_front_window_m = -1;  // --centre-front-window M (< 0: the preset's)
  // --verifier-features N (0 all, 21 format 1) and --exclude-features a,b,...: what the trained
  // model reads (VerifierTrainingOptions::features, excluded).
  size_t verifier_features = 0;
  std::vector<std::string> excluded_features;
  // --variant FILE:N[:a,b,...] (repeatable): more models trained on the same measured frames.
  struct Variant {
    std::string out;
    size_t features = 0;
    std::vector<std::string> excluded;
  };
  std::vector<Variant> variants;
  bool family_holdout = false;  // --family-holdout: leave-one-family-out figures per model
  bool border_centre = false;   // --border-centre: HeadLocatorOptions::border_centre on
  // --place NAME: every person at that place (a development set); --head-depth MIN:MAX.
  std::vector<WorkcellPlace> places;
  WorkcellSceneOptions scene_options;
  // --sensor-effects NAME (the evaluation's pairs: none, realistic, realistic-exact-rig or
  // only-PART) and what it chooses.
  std::string sensor_effects = "none";
  EffectsChoice eval_effects;
  // --train-sensor-effects S (with --train-verifier): a share S of the fit and validation scenes
  // (by a hash of the seed of their own) passed through realistic_sensor_effects(seed); the
  // threshold check scenes never.
  double train_sensor_effects = 0.0;
  bool train_sensor_effects_exact_rig = false;  // S:exact-rig: without the calibration error
  // --presmooth SIGMA (an experiment): both views Gaussian-blurred (sigma px) before the disparity
  // and the skin model, after any sensor effects; 0 off.
  double presmooth = 0.0;
  // --disparity-presmooth SIGMA: DisparityOptions::presmooth_sigma (only the matching is blurred)
  double disparity_presmooth = -1.0;  // < 0: the preset's
  int block = 0;                      // --block B: the SAD window (0: the preset's)
  bool disparity_study = false;       // --disparity-study: the engine variants on the heads' pixels
  // --train-mix KIND:SHARE,... (with --train-verifier; parse_workcell_mix): shares of the fit and
  // validation scenes drawn with every person at the border, pillar, beam or clutter place, or
  // (near) with heads 0.7-2 m away at TRAIN's places, the rest as before; the threshold check
  // scenes are never mixed.
  WorkcellMix mix;
  // --band-thresholds IN (with --out OUT): distance-banded thresholds for IN's model, chosen on
  // the validation frames (greedy allocation of the budget) and raised on the check scenes at
  // this run's range and at the preset's 64; --bands E,E,.../E,...: the bands' upper depths (one
  // set per output file); --dev-scenes N: the near and border development sets replayed too.
  std::string band_in;
  std::vector<std::vector<double>> band_sets{{1.5, 2.5, 3.5}};
  int dev_scenes = 60;
  // --near-search T,T,...:D (with --band-thresholds): the frames measured at the lowest T (both
  // passes), each T replayed as the search threshold of candidates nearer than D m (the rest at
  // the preset's), the bands chosen again for each (the first set of --bands).
  std::vector<double> near_search;
  double near_search_depth_m = 2.0;
};

// Which of the mixed kinds training scene seed is: 0 as before, else 1 + its index in
// kWorkcellMixKinds (1 border, 2 near, 3 pillar, 4 beam, 5 clutter). A hash of the seed alone
// (splitmix64), independent of the floor variant (k mod 4) and of the scene's draw.
// splitmix64's finaliser of z as a number in [0, 1).
double unit_hash(std::uint64_t z) {
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
  z ^= z >> 31;
  return static_cast<double>(z >> 11) * 0x1.0p-53;
}

int training_mix_kind(std::uint64_t seed, const WorkcellMix& mix) {
  return mix.kind_at(unit_hash(seed + 0x9E3779B97F4A7C15ULL * 0x6D1Dull));
}

// Whether a training scene's pair gets the sensor effects (--train-sensor-effects): a hash of
// its seed of its own (not training_mix_kind's), below the share.
bool training_sensor_effects(std::uint64_t seed, double share) {
  return unit_hash(seed * 0xD1B54A32D192ED03ULL + 0x8CB92BA72F3D8DD7ULL) < share;
}

// The pair through the sensor chain (sensor_effects.h) in place: realistic_sensor_effects(seed),
// with the rig's rotation error and row offset at 0 when exact_rig. The truth stays the ideal
// scene's. only: every other effect of the draw off (lens: with the exact rig; cameras:
// exposure, gain, white balance and vignetting; motion: blur and rolling shutter).
void apply_realistic_effects(SyntheticScene& scene, std::uint64_t seed, const EffectsChoice& c) {
  SensorEffects e = realistic_sensor_effects(seed);
  const std::string& only = c.only;
  if (c.exact_rig || !only.empty()) {
    e.lens.rotation_error_deg = {0, 0, 0};
    e.lens.vertical_offset_px = 0;
  }
  if (!only.empty()) {
    const SensorEffects off;
    if (only != "lens") e.lens = off.lens;
    if (only != "cameras") e.left_camera = e.right_camera = off.left_camera;
    if (only != "motion") e.motion_blur = off.motion_blur, e.rolling_shutter = off.rolling_shutter;
    if (only != "noise") e.noise = off.noise;
    if (only != "bayer") e.bayer = false;
    if (only != "jpeg") e.jpeg_quality = 0;
  }
  const SensorEffectsResult r =
      apply_sensor_effects({scene.left, scene.right, {}, {}}, scene.rig, e, seed);
  scene.left = r.left;
  scene.right = r.right;
}

// The --train-mix part of a model's command provenance: border and near alone as before
// ("border:B,near:N"), else the kinds with a share.
std::string mix_provenance(const WorkcellMix& mix) {
  if (mix.empty()) return {};
  const bool old_kinds = std::all_of(mix.shares + 2, mix.shares + kWorkcellMixKindCount,
                                     [](double s) { return s == 0; });
  if (!old_kinds) return " --train-mix " + mix.describe();
  return " --train-mix border:" + significant(mix.shares[0]) +
         ",near:" + significant(mix.shares[1]);
}

std::vector<std::string> split_names(const std::string& list) {
  std::vector<std::string> v;
  size_t start = 0;
  while (start <= list.size()) {
    const size_t end = std::min(list.find(',', start), list.size());
    if (end > start) v.push_back(list.substr(start, end - start));
    start = end + 1;
  }
  return v;
}

WorkcellArgs parse_workcell_args(int argc, char** argv) {
  WorkcellArgs a;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    const auto next = [&]() -> std::string {
      if (i + 1 >= argc) throw OptionError(k + " needs a value");
      return argv[++i];
    };
    if (k == "--workcell") continue;
    if (k == "--domain") {
      const std::string d = next();
      if (d == "train")
        a.domains = {WorkcellDomain::kTrain};
      else if (d == "test")
        a.domains = {WorkcellDomain::kTest};
      else if (d != "both")
        throw OptionError("--domain = " + d + ": expected train, test or both");
    } else if (k == "--scenes") {
      a.scenes = std::stoi(next());
      a.scenes_given = true;
    } else if (k == "--first-seed") {
      a.first_seed = std::stoull(next());
      a.seed_given = true;
    } else if (k == "--hand-cuts") {
      a.hand_cuts = true;
    } else if (k == "--verifier") {
      a.verifier = next();
    } else if (k == "--verifier-threshold") {
      a.verifier_threshold = std::stod(next());
    } else if (k == "--train-verifier") {
      a.train = true;
    } else if (k == "--recheck-verifier") {
      a.recheck = next();
    } else if (k == "--out") {
      a.out = next();
    } else if (k == "--validation-scenes") {
      a.validation_scenes = std::stoi(next());
    } else if (k == "--max-disparity") {
      const std::string v = next();
      if (v == "auto")
        a.auto_disparity = true;
      else
        a.max_disparity = std::stoi(v);
    } else if (k == "--check-scenes") {
      a.check_scenes = std::stoi(next());
    } else if (k == "--check-first-seed") {
      a.check_first_seed = std::stoull(next());
    } else if (k == "--target-false-heads") {
      a.target_false_heads = std::stod(next());
    } else if (k == "--skin-model") {
      a.skin_model = next();
    } else if (k == "--threshold") {
      a.threshold = std::stod(next());
    } else if (k == "--write-scenes") {
      a.write_scenes = next();
    } else if (k == "--losses") {
      a.losses = true;
    } else if (k == "--centre-front-window") {
      a.centre_front_window_m = std::stod(next());
    } else if (k == "--verifier-features") {
      a.verifier_features = std::stoul(next());
    } else if (k == "--exclude-features") {
      a.excluded_features = split_names(next());
    } else if (k == "--variant") {
      const std::string v = next();
      const size_t c1 = v.find(':');
      if (c1 == std::string::npos || c1 == 0) {
        throw OptionError("--variant " + v + ": expected FILE:N[:feature,feature,...]");
      }
      WorkcellArgs::Variant var;
      var.out = v.substr(0, c1);
      const size_t c2 = v.find(':', c1 + 1);
      var.features = std::stoul(v.substr(c1 + 1, c2 == std::string::npos ? c2 : c2 - c1 - 1));
      if (c2 != std::string::npos) var.excluded = split_names(v.substr(c2 + 1));
      a.variants.push_back(var);
    } else if (k == "--band-thresholds") {
      a.band_in = next();
    } else if (k == "--bands") {
      a.band_sets.clear();
      const std::string v = next();
      size_t from = 0;
      for (;;) {
        const size_t slash = v.find('/', from);
        std::vector<double> edges;
        for (const std::string& e :
             split_names(v.substr(from, slash == std::string::npos ? slash : slash - from))) {
          edges.push_back(std::stod(e));
        }
        if (edges.empty()) throw OptionError("--bands " + v + ": an empty set of band edges");
        a.band_sets.push_back(edges);
        if (slash == std::string::npos) break;
        from = slash + 1;
      }
    } else if (k == "--near-search") {
      const std::string v = next();
      const size_t c = v.find(':');
      if (c == std::string::npos) throw OptionError("--near-search " + v + ": expected T,T,...:D");
      for (const std::string& t : split_names(v.substr(0, c)))
        a.near_search.push_back(std::stod(t));
      a.near_search_depth_m = std::stod(v.substr(c + 1));
    } else if (k == "--dev-scenes") {
      a.dev_scenes = std::stoi(next());
    } else if (k == "--border-centre") {
      a.border_centre = true;
    } else if (k == "--family-holdout") {
      a.family_holdout = true;
    } else if (k == "--place") {
      a.places = {parse_workcell_place(next())};
    } else if (k == "--head-depth") {
      const std::string v = next();
      const size_t c = v.find(':');
      if (c == std::string::npos) throw OptionError("--head-depth " + v + ": expected MIN:MAX");
      a.scene_options.min_head_depth_m = std::stod(v.substr(0, c));
      a.scene_options.max_head_depth_m = std::stod(v.substr(c + 1));
      a.scene_options.validate();
    } else if (k == "--train-mix") {
      a.mix = parse_workcell_mix(next());
    } else if (k == "--train-sensor-effects") {
      std::string v = next();
      const std::string exact = ":exact-rig";
      if (v.size() > exact.size() && v.compare(v.size() - exact.size(), exact.size(), exact) == 0) {
        a.train_sensor_effects_exact_rig = true;
        v.resize(v.size() - exact.size());
      }
      a.train_sensor_effects = std::stod(v);
      if (!(a.train_sensor_effects >= 0 && a.train_sensor_effects <= 1)) {
        throw OptionError("--train-sensor-effects: expected a share 0..1 (S or S:exact-rig)");
      }
    } else if (k == "--disparity-presmooth") {
      a.disparity_presmooth = std::stod(next());
    } else if (k == "--disparity-study") {
      a.disparity_study = true;
    } else if (k == "--block") {
      a.block = std::stoi(next());
    } else if (k == "--presmooth") {
      a.presmooth = std::stod(next());
      if (!(a.presmooth >= 0 && a.presmooth <= 5)) throw OptionError("--presmooth: 0..5 px");
    } else if (k == "--sensor-effects") {
      a.sensor_effects = next();
      const std::string& e = a.sensor_effects;
      const bool only = e == "only-lens" || e == "only-cameras" || e == "only-motion" ||
                        e == "only-noise" || e == "only-bayer" || e == "only-jpeg";
      if (e != "none" && e != "realistic" && e != "realistic-exact-rig" && !only) {
        throw OptionError("--sensor-effects " + e +
                          ": expected none, realistic, realistic-exact-rig or only-lens, "
                          "only-cameras, only-motion, only-noise, only-bayer, only-jpeg");
      }
      a.eval_effects = {e != "none", e == "realistic-exact-rig", only ? e.substr(5) : ""};
    } else {
      throw OptionError("unknown option " + k + " (with --workcell)");
    }
  }
  if (a.train) {
    if (a.out.empty()) throw OptionError("--train-verifier needs --out MODEL.yml");
    if (!a.seed_given) a.first_seed = 7000;
    if (!a.scenes_given) a.scenes = 600;
    a.domains = {WorkcellDomain::kTrain};  // never the TEST families
  } else if (!a.mix.empty()) {
    throw OptionError("--train-mix needs --train-verifier");
  }
  if (!a.recheck.empty()) {
    if (a.train) throw OptionError("--recheck-verifier and --train-verifier exclude each other");
    if (a.out.empty()) throw OptionError("--recheck-verifier needs --out MODEL.yml");
    a.domains = {WorkcellDomain::kTrain};
  }
  if (!a.band_in.empty()) {
    if (a.train || !a.recheck.empty())
      throw OptionError("--band-thresholds excludes --train-verifier and --recheck-verifier");
    if (a.out.empty()) throw OptionError("--band-thresholds needs --out MODEL.yml");
    if (split_names(a.out).size() != a.band_sets.size()) {
      throw OptionError("--band-thresholds: --out names " +
                        std::to_string(split_names(a.out).size()) + " files for " +
                        std::to_string(a.band_sets.size()) + " sets of --bands");
    }
    if (!a.seed_given) a.first_seed = 7000;
    if (!a.scenes_given) a.scenes = 600;
    a.domains = {WorkcellDomain::kTrain};
  }
  if (a.hand_cuts && !a.verifier.empty())
    throw OptionError("--hand-cuts and --verifier exclude each other");
  return a;
}

const char* distance_band(double d) { return d < 2.0 ? "< 2 m" : (d < 3.0 ? "2-3 m" : ">= 3 m"); }

void print_table(const std::string& title, const std::map<std::string, Tally>& rows) {
  std::cout << "| " << title << " | frames | visible heads | found within 10 cm | within 2 m found "
            << "| false heads / frame | posters taken | within 25 cm | skin share "
               "|\n|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& [name, t] : rows) {
    std::cout << "| " << name << " | " << (t.frames ? std::to_string(t.frames) : "-") << " | "
              << t.heads << " | "
              << (t.heads ? percent(static_cast<double>(t.found) / t.heads) : "-") << " | "
              << (t.near ? percent(static_cast<double>(t.near_found) / t.near) + " of " +
                               std::to_string(t.near)
                         : "-")
              << " | " << (t.frames ? fixed(static_cast<double>(t.false_heads) / t.frames, 3) : "-")
              << " | "
              << (t.frames ? std::to_string(t.poster_hits) + " of " + std::to_string(t.posters)
                           : "-")
              << " | " << (t.heads ? percent(static_cast<double>(t.found_25) / t.heads) : "-")
              << " | " << (t.heads ? percent(t.skin_share / t.heads) : "-") << " |\n";
  }
  std::cout << "\n";
}

// The disparity engine and head options of one scene: the preset's (or --max-disparity N's) range,
// or with auto the scene's rig's (max_disparity_for_rig, nearest head 0.8 m), the left columns the
// engine cannot measure left out as LocatePipeline does (head_options_for). One engine per range.
class SceneRanges {
 public:
  SceneRanges(const WorkcellArgs& args, const LocatePipelineOptions& po,
              const HeadLocatorOptions& ho)
      : auto_(args.auto_disparity), po_(po), ho_(ho) {}
  int range(const Rig& rig) const {
    return auto_ ? max_disparity_for_rig(rig, kNearestHeadM) : po_.disparity.max_disparity;
  }
  DisparityEngine& engine(const Rig& rig) {
    const int n = range(rig);
    auto it = engines_.find(n);
    if (it == engines_.end()) {
      DisparityOptions d = po_.disparity;
      d.max_disparity = n;
      it = engines_.emplace(n, DisparityEngine(d)).first;
    }
    return it->second;
  }
  HeadLocatorOptions head_options(const Rig& rig) const {
    if (!auto_) return ho_;
    DisparityOptions d = po_.disparity;
    d.max_disparity = range(rig);
    HeadLocatorOptions o = ho_;
    o.unreliable_left_px = head_options_for(po_.head, d).unreliable_left_px;
    return o;
  }
  std::string describe() const {
    return auto_ ? "each scene's rig's (max_disparity_for_rig, nearest head " +
                       significant(kNearestHeadM) + " m)"
                 : std::to_string(po_.disparity.max_disparity) + " disparities";
  }
  static constexpr double kNearestHeadM = 0.8;  // headloc locate's default

 private:
  bool auto_;
  LocatePipelineOptions po_;
  HeadLocatorOptions ho_;
  std::map<int, DisparityEngine> engines_;
};

// --train-verifier: measured candidates of TRAIN scenes with their truth, the fit, the file.
// The floor a training frame is measured with (issue 11: "the person in front of a wall with no
// floor in view is found"). Every TRAIN scene shows a floor, so with the rig's surveyed plane
// alone the verifier never saw a candidate without one (floor_known constant, height 0 never
// seen). Every scene k of the fit and of the validation frames is measured with the rig's floor
// (surveyed, as the evaluation and a calibrated cell), and odd k once more, without it:
//   k mod 4 = 1: no floor in the rig, the locator fits one to the disparity (a rig from
//                headloc-calibrate; the fit may refuse);
//   k mod 4 = 3: no floor at all (no floor in view or the fit refused: no height gate, no
//                height, no level surface, the body strip along the camera's -y).
//   k mod 4 = 2: the rig's floor, with 30% of the measured disparities dropped at random (holes
//                the engine did not leave: a sparser disparity than the renderer's textures
//                give, as on weakly textured real scenes).
enum class TrainingFloor { kRig, kFitted, kNone, kHoles };
TrainingFloor training_floor(int k) {
  switch (k % 4) {
    case 1:
      return TrainingFloor::kFitted;
    case 3:
      return TrainingFloor::kNone;
    case 2:
      return TrainingFloor::kHoles;
    default:
      return TrainingFloor::kRig;
  }
}

VerifierFrame measure_frame(const SyntheticScene& scene, TrainingFloor floor,
                            HeadLocatorOptions measure_options, SceneRanges& ranges,
                            const SkinClassifier& skin) {
  const HeadLocatorOptions range_options = ranges.head_options(scene.rig);
  measure_options.unreliable_left_px = range_options.unreliable_left_px;
  Rig rig = scene.rig;
  if (floor == TrainingFloor::kFitted || floor == TrainingFloor::kNone) {
    rig.floor_plane.reset();
    rig.camera_height.reset();
  }
  measure_options.estimate_floor = floor == TrainingFloor::kFitted;
  const HeadLocator locator(rig, measure_options);
  const DisparityResult& dr = ranges.engine(scene.rig).compute(scene.left, scene.right);
  cv::Mat disparity = dr.disparity, valid = dr.valid;
  if (floor == TrainingFloor::kHoles) {
    disparity = dr.disparity.clone();
    valid = dr.valid.clone();
    std::mt19937 rng(static_cast<unsigned>(scene.rig.focal_px() * 1000) ^ 0x5eedu);
    for (int v = 0; v < disparity.rows; ++v) {
      for (int u = 0; u < disparity.cols; ++u) {
        if (rng() % 10 < 3) {
          disparity.at<float>(v, u) = std::numeric_limits<float>::quiet_NaN();
          if (!valid.empty()) valid.at<std::uint8_t>(v, u) = 0;
        }
      }
    }
  }
  cv::Mat mask;
  skin.classify(scene.left, mask);
  const HeadLocatorResult r = locator.locate(scene.left, disparity, mask, scene.right, valid);
  VerifierFrame f;
  for (size_t t = 0; t < scene.heads.size(); ++t) {
    const SyntheticHead& h = scene.heads[t];
    if (h.in_image && h.visible_fraction >= 0.5) {
      f.required.push_back(static_cast<int>(t));
      f.required_depth_m.push_back(h.center_left[2]);
    }
  }
  for (const HeadDetection& d : r.rejected) {
    VerifierCandidate c;
    c.head = d;
    double best = 1e9;
    for (size_t t = 0; t < scene.heads.size(); ++t) {
      const double e = cv::norm(d.center_left - scene.heads[t].center_left);
      if (e < best) {
        best = e;
        c.truth = e <= 0.10 ? static_cast<int>(t) : -1;
      }
    }
    c.near_truth = best <= 0.25;
    f.candidates.push_back(c);
  }
  return f;
}

// The threshold check: TRAIN scenes of their own (seeds --check-first-seed.., rig floor, the
// range of `ranges`), on which model.threshold is raised step by step until at most
// --target-false-heads false heads per frame are replayed. Returns the provenance line; `from`
// names where the threshold came from.
std::vector<VerifierFrame> check_frames(const WorkcellArgs& args, const HeadLocatorOptions& ho,
                                        SceneRanges& ranges, const SkinClassifier& skin,
                                        const SyntheticTextures& tex, const HeadLibrary& lib) {
  const WorkcellDomainSpec spec = workcell_domain(WorkcellDomain::kTrain);
  std::vector<VerifierFrame> check;
  for (int k = 0; k < args.check_scenes; ++k) {
    const std::uint64_t seed = args.check_first_seed + static_cast<std::uint64_t>(k);
    const WorkcellScene ws = random_workcell_scene(spec, k, seed, tex, lib);
    check.push_back(
        measure_frame(render_scene(ws.options, tex), TrainingFloor::kRig, ho, ranges, skin));
    std::cerr << "\rthreshold check scene " << k + 1 << " of " << args.check_scenes << std::flush;
  }
  std::cerr << "\n";
  return check;
}

std::string check_threshold(const WorkcellArgs& args, HeadVerifier& model, const std::string& from,
                            const HeadLocatorOptions& ho, const std::vector<VerifierFrame>& check,
                            double step) {
  const double chosen = model.threshold;
  VerifierReplay r = replay_verifier(check, model, model.threshold, ho);
  while (r.false_heads_per_frame() > args.target_false_heads && model.threshold + step < 1) {
    model.threshold += step;
    r = replay_verifier(check, model, model.threshold, ho);
  }
  return "seeds " + std::to_string(args.check_first_seed) + ".." +
         std::to_string(args.check_first_seed + static_cast<std::uint64_t>(args.check_scenes) - 1) +
         " (rig floor): " + from + " " + significant(chosen) + " raised to " +
         significant(model.threshold) + ": " + std::to_string(r.found) + " of " +
         std::to_string(r.required) + " found, " + std::to_string(r.false_heads) +
         " false heads in " + std::to_string(r.frames) + " frames (replayed)";
}

// --recheck-verifier IN --out OUT: the threshold check of IN repeated at this run's range
// (--max-disparity), the threshold raised until the budget holds there too; OUT is IN with that
// threshold and a provenance line per recheck (threshold_check_<range>). So one model meets the
// budget on TRAIN at both the rig's range (headloc locate) and the preset's 64 (the monitor).
// IN and OUT may be comma-separated lists of the same length (one set of check frames for all).
int recheck_verifier(const WorkcellArgs& args, HeadLocatorOptions ho,
                     const LocatePipelineOptions& po, const SyntheticTextures& tex,
                     const HeadLibrary& lib) {
  ho.decision = HeadDecision::kMeasureOnly;
  SceneRanges ranges(args, po, ho);
  const SkinClassifier skin(read_skin_model(args.skin_model), po.skin);
  const std::vector<std::string> ins = split_names(args.recheck), outs = split_names(args.out);
  if (ins.size() != outs.size()) {
    throw OptionError("--recheck-verifier and --out name different numbers of files");
  }
  std::vector<HeadVerifier> models;
  models.reserve(ins.size());
  for (const std::string& in : ins) models.push_back(read_head_verifier(in));
  const std::vector<VerifierFrame> check = check_frames(args, ho, ranges, skin, tex, lib);
  const std::string range =
      args.auto_disparity ? "auto" : std::to_string(po.disparity.max_disparity);
  for (size_t i = 0; i < ins.size(); ++i) {
    HeadVerifier& model = models[i];
    const std::string line = check_threshold(args, model, "the model's", ho, check,
                                             VerifierTrainingOptions{}.threshold_step) +
                             "; range " + ranges.describe();
    model.provenance["threshold_check_" + range] = line;
    model.provenance["recheck_command"] =
        "head_eval --workcell --recheck-verifier " +
        std::filesystem::path(ins[i]).filename().string() + " --out " +
        std::filesystem::path(outs[i]).filename().string() + " --check-scenes " +
        std::to_string(args.check_scenes) + " --check-first-seed " +
        std::to_string(args.check_first_seed) + " --target-false-heads " +
        significant(args.target_false_heads) + " --max-disparity " + range;
    write_head_verifier(outs[i], model);
    std::cout << "threshold recheck: " << line << "\nwrote " << outs[i] << ": threshold "
              << significant(model.threshold) << "\n";
  }
  return 0;
}

// --band-thresholds IN --out OUT[,OUT2...] [--bands E,.../E,...]: distance-banded thresholds for
// IN's model (its trees and calibration unchanged), TRAIN only: the validation frames of
// --train-verifier (seeds S+N..S+N+M-1, the same floor repeats), the greedy allocation of the
// budget over the bands on them (allocate_band_thresholds), then the threshold check per band on
// the check scenes at this run's range and at the preset's 64 (raise_band_thresholds). Prints the
// replays per band of IN's single threshold and of each banded model on every set, the near and
// border development sets (seeds 9000.., --dev-scenes) included.
std::string band_line(const std::vector<double>& edges, const std::vector<double>& t) {
  std::string s;
  for (size_t b = 0; b < t.size(); ++b) {
    if (b > 0) s += ", ";
    s += (b == 0 ? "< " + significant(edges[0])
                 : (b == edges.size() ? ">= " + significant(edges[b - 1])
                                      : significant(edges[b - 1]) + "-" + significant(edges[b]))) +
         " m: " + significant(t[b]);
  }
  return s;
}

// The heads nearer than `edge` found by m's decisions: the same thresholds with `edge` added to
// the bands' edges (the band it splits keeps its threshold on both sides).
std::pair<int, int> found_nearer(const std::vector<VerifierFrame>& frames, const HeadVerifier& m,
                                 const HeadLocatorOptions& ho, double edge) {
  HeadVerifier p = m;
  std::vector<double> up = m.banded() ? m.band_upper_depth_m : std::vector<double>{};
  std::vector<double> thr = m.banded() ? m.band_thresholds : std::vector<double>{m.threshold};
  const size_t k = static_cast<size_t>(std::lower_bound(up.begin(), up.end(), edge) - up.begin());
  if (k == up.size() || up[k] != edge) {
    up.insert(up.begin() + static_cast<std::ptrdiff_t>(k), edge);
    thr.insert(thr.begin() + static_cast<std::ptrdiff_t>(k), thr[k]);
  }
  p.band_upper_depth_m = up;
  p.band_thresholds = thr;
  std::vector<VerifierReplay> bands;
  replay_verifier_banded(frames, p, ho, nullptr, &bands);
  int found = 0, required = 0;
  for (size_t b = 0; b <= k; ++b) found += bands[b].found, required += bands[b].required;
  return {found, required};
}

void print_band_replay(const std::string& set, const std::string& model,
                       const std::vector<VerifierFrame>& frames, const HeadVerifier& m,
                       const HeadLocatorOptions& ho) {
  std::vector<VerifierReplay> bands;
  const VerifierReplay r = replay_verifier_banded(frames, m, ho, nullptr, &bands);
  const auto [near_found, near_required] = found_nearer(frames, m, ho, 2.0);
  std::cout << "| " << set << " | " << model << " | " << r.found << " of " << r.required << " ("
            << percent(r.found_share()) << ") | " << near_found << " of " << near_required << " | "
            << r.false_heads << " in " << r.frames << " (" << fixed(r.false_heads_per_frame(), 3)
            << ") |";
  for (const VerifierReplay& b : bands) {
    std::cout << " " << b.found << "/" << b.required << ", " << b.false_heads << " |";
  }
  std::cout << "\n";
}

std::vector<VerifierFrame> dev_frames(const WorkcellArgs& args, const HeadLocatorOptions& ho,
                                      SceneRanges& ranges, const SkinClassifier& skin,
                                      const SyntheticTextures& tex, const HeadLibrary& lib,
                                      bool border) {
  WorkcellDomainSpec spec = workcell_domain(WorkcellDomain::kTrain);
  WorkcellSceneOptions so;
  if (border) {
    spec.places = {WorkcellPlace::kBorder};
  } else {
    so.min_head_depth_m = 0.7;
    so.max_head_depth_m = 2.0;
  }
  std::vector<VerifierFrame> out;
  for (int k = 0; k < args.dev_scenes; ++k) {
    const std::uint64_t seed = 9000 + static_cast<std::uint64_t>(k);
    const WorkcellScene ws = random_workcell_scene(spec, k, seed, tex, lib, so);
    out.push_back(
        measure_frame(render_scene(ws.options, tex), TrainingFloor::kRig, ho, ranges, skin));
    std::cerr << "\r" << (border ? "border" : "near") << " development scene " << k + 1 << " of "
              << args.dev_scenes << std::flush;
  }
  std::cerr << "\n";
  return out;
}

int band_thresholds(const WorkcellArgs& args, HeadLocatorOptions ho,
                    const LocatePipelineOptions& po, const SyntheticTextures& tex,
                    const HeadLibrary& lib) {
  ho.decision = HeadDecision::kMeasureOnly;
  const HeadVerifier in = read_head_verifier(args.band_in);
  // --near-search: measure at the lowest threshold asked for; the preset's stays the filter.
  const double search_skin = ho.score_threshold, search_depth_only = ho.depth_only_score_threshold;
  double lowest = std::min(search_skin, search_depth_only);
  for (double t : args.near_search) lowest = std::min(lowest, t);
  ho.score_threshold = std::min(ho.score_threshold, lowest);
  ho.depth_only_score_threshold = std::min(ho.depth_only_score_threshold, lowest);
  SceneRanges ranges(args, po, ho);
  WorkcellArgs args64 = args;
  args64.auto_disparity = false;
  LocatePipelineOptions po64 = po;
  po64.disparity.max_disparity = LocatePipelineOptions::workcell_defaults().disparity.max_disparity;
  HeadLocatorOptions ho64 = head_options_for(po.head, po64.disparity);
  ho64.same_person_radius_m = 0;
  ho64.decision = HeadDecision::kMeasureOnly;
  ho64.verifier = ho.verifier;
  ho64.score_threshold = ho.score_threshold;
  ho64.depth_only_score_threshold = ho.depth_only_score_threshold;
  SceneRanges ranges64(args64, po64, ho64);
  const SkinClassifier skin(read_skin_model(args.skin_model), po.skin);
  const WorkcellDomainSpec spec = workcell_domain(WorkcellDomain::kTrain);
  std::vector<VerifierFrame> validation;
  for (int j = 0; j < args.validation_scenes; ++j) {
    const int k = args.scenes + j;  // as --train-verifier numbers its scenes
    const std::uint64_t seed = args.first_seed + static_cast<std::uint64_t>(k);
    const WorkcellScene ws = random_workcell_scene(spec, k, seed, tex, lib);
    const SyntheticScene scene = render_scene(ws.options, tex);
    std::vector<TrainingFloor> floors = {TrainingFloor::kRig};
    if (training_floor(k) != TrainingFloor::kRig) floors.push_back(training_floor(k));
    for (TrainingFloor fl : floors)
      validation.push_back(measure_frame(scene, fl, ho, ranges, skin));
    std::cerr << "\rvalidation scene " << j + 1 << " of " << args.validation_scenes << std::flush;
  }
  std::cerr << "\n";
  const std::vector<VerifierFrame> check = check_frames(args, ho, ranges, skin, tex, lib);
  const std::vector<VerifierFrame> check64 = check_frames(args64, ho64, ranges64, skin, tex, lib);
  std::vector<VerifierFrame> near_all, border_all;
  if (args.dev_scenes > 0) {
    near_all = dev_frames(args, ho, ranges, skin, tex, lib, false);
    border_all = dev_frames(args, ho, ranges, skin, tex, lib, true);
  }
  // The candidates the locator would search at near threshold t (nearer than the depth; the
  // candidate centre's depth stands for its slice's): t = 2 keeps the preset's search alone.
  const auto searched = [&](const std::vector<VerifierFrame>& frames, double t) {
    std::vector<VerifierFrame> out = frames;
    for (VerifierFrame& f : out) {
      std::vector<VerifierCandidate> kept;
      for (const VerifierCandidate& c : f.candidates) {
        const double preset = c.head.depth_only ? search_depth_only : search_skin;
        if (c.head.score >= preset ||
            (c.head.center_left[2] < args.near_search_depth_m && c.head.score >= t)) {
          kept.push_back(c);
        }
      }
      f.candidates = std::move(kept);
    }
    return out;
  };
  const std::vector<VerifierFrame> validation_all = std::move(validation);
  validation = searched(validation_all, 2);
  const std::vector<VerifierFrame> near = searched(near_all, 2), border = searched(border_all, 2);
  const std::vector<VerifierFrame> check_p = searched(check, 2), check64_p = searched(check64, 2);
  const std::vector<std::string> outs = split_names(args.out);
  std::vector<HeadVerifier> models;
  const std::string range =
      args.auto_disparity ? "auto" : std::to_string(po.disparity.max_disparity);
  for (size_t i = 0; i < outs.size(); ++i) {
    BandThresholdOptions bo;
    bo.band_upper_depth_m = args.band_sets[i];
    bo.target_false_heads_per_frame = args.target_false_heads;
    VerifierReplay rv, rc, rc64;
    const std::vector<double> chosen = allocate_band_thresholds(validation, in, bo, ho, &rv);
    const std::vector<double> raised = raise_band_thresholds(check_p, in, chosen, bo, ho, &rc);
    const std::vector<double> raised64 =
        raise_band_thresholds(check64_p, in, raised, bo, ho64, &rc64);
    HeadVerifier m = in;
    m.band_upper_depth_m = bo.band_upper_depth_m;
    m.band_thresholds = raised64;
    const auto seeds = [](std::uint64_t a, int n) {
      return std::to_string(a) + ".." + std::to_string(a + static_cast<std::uint64_t>(n) - 1);
    };
    const auto replay_line = [](const VerifierReplay& r) {
      return std::to_string(r.found) + " of " + std::to_string(r.required) + " found, " +
             std::to_string(r.false_heads) + " false heads in " + std::to_string(r.frames) +
             " frames (replayed)";
    };
    m.provenance["band_thresholds"] =
        "validation seeds " +
        seeds(args.first_seed + static_cast<std::uint64_t>(args.scenes), args.validation_scenes) +
        " (the training's floor repeats), greedy allocation of " +
        significant(args.target_false_heads) +
        " false heads / frame: " + band_line(bo.band_upper_depth_m, chosen) + "; " +
        replay_line(rv) + "; check seeds " + seeds(args.check_first_seed, args.check_scenes) +
        " at range " + range + ": " + band_line(bo.band_upper_depth_m, raised) + ", " +
        replay_line(rc) + "; at 64: " + band_line(bo.band_upper_depth_m, raised64) + ", " +
        replay_line(rc64);
    m.provenance["band_command"] =
        "head_eval --workcell --band-thresholds " +
        std::filesystem::path(args.band_in).filename().string() + " --out " +
        std::filesystem::path(outs[i]).filename().string() + " --bands " +
        [&] {
          std::string e;
          for (double d : bo.band_upper_depth_m) {
            if (!e.empty()) e += ',';
            e += significant(d);
          }
          return e;
        }() +
        " --scenes " + std::to_string(args.scenes) + " --validation-scenes " +
        std::to_string(args.validation_scenes) + " --first-seed " +
        std::to_string(args.first_seed) + " --check-scenes " + std::to_string(args.check_scenes) +
        " --check-first-seed " + std::to_string(args.check_first_seed) + " --target-false-heads " +
        significant(args.target_false_heads) + " --max-disparity " + range;
    write_head_verifier(outs[i], m);
    std::cout << "wrote " << outs[i] << ": " << m.provenance["band_thresholds"] << "\n";
    models.push_back(m);
  }
  std::cout
      << "\n| set | model | found | near (< 2 m) found | false heads | per band (found/visible, "
         "false heads) |\n|---|---|---|---|---|---|\n";
  const std::vector<std::pair<std::string, const std::vector<VerifierFrame>*>> sets = {
      {"validation", &validation},
      {"check " + range, &check_p},
      {"check 64", &check64_p},
      {"near dev", &near},
      {"border dev", &border}};
  for (const auto& [name, frames] : sets) {
    if (frames->empty()) continue;
    const bool at64 = name == "check 64";
    // IN's single threshold in every band of the first set (the same decisions, counted by band).
    HeadVerifier flat = in;
    flat.band_upper_depth_m = args.band_sets[0];
    flat.band_thresholds.assign(args.band_sets[0].size() + 1, in.threshold);
    print_band_replay(name, "single " + significant(in.threshold), *frames, flat, at64 ? ho64 : ho);
    for (size_t i = 0; i < models.size(); ++i) {
      print_band_replay(name, std::filesystem::path(outs[i]).filename().string(), *frames,
                        models[i], at64 ? ho64 : ho);
    }
  }
  // --near-search: for each near search threshold, the bands of the first set chosen again on
  // the frames that search offers, and their replays.
  for (const double t : args.near_search) {
    BandThresholdOptions bo;
    bo.band_upper_depth_m = args.band_sets[0];
    bo.target_false_heads_per_frame = args.target_false_heads;
    const std::vector<VerifierFrame> v = searched(validation_all, t), c = searched(check, t),
                                     c64 = searched(check64, t), n = searched(near_all, t),
                                     b = searched(border_all, t);
    const std::vector<double> chosen = allocate_band_thresholds(v, in, bo, ho);
    const std::vector<double> raised = raise_band_thresholds(c, in, chosen, bo, ho);
    HeadVerifier m = in;
    m.band_upper_depth_m = bo.band_upper_depth_m;
    m.band_thresholds = raise_band_thresholds(c64, in, raised, bo, ho64);
    const std::string name = "near search " + significant(t) + " (< " +
                             significant(args.near_search_depth_m) +
                             " m): " + band_line(bo.band_upper_depth_m, m.band_thresholds);
    std::cout << "\n"
              << name << " (validation " << band_line(bo.band_upper_depth_m, chosen) << ")\n";
    for (const auto& [set, frames] :
         std::vector<std::pair<std::string, const std::vector<VerifierFrame>*>>{
             {"validation", &v},
             {"check " + range, &c},
             {"check 64", &c64},
             {"near dev", &n},
             {"border dev", &b}}) {
      if (!frames->empty()) {
        print_band_replay(set, "near search " + significant(t), *frames, m,
                          set == "check 64" ? ho64 : ho);
      }
    }
  }
  return 0;
}

// The measured TRAIN frames of --train-verifier, with each frame's families and floor.
struct TrainingFrames {
  std::vector<VerifierFrame> fit, validation, check;
  std::vector<std::string> fit_lighting, fit_mounting, validation_lighting, validation_mounting;
  std::vector<TrainingFloor> validation_floor;  // per validation frame
};

std::vector<VerifierFrame> frames_where(const std::vector<VerifierFrame>& frames,
                                        const std::vector<std::string>& family,
                                        const std::string& value, bool equal) {
  std::vector<VerifierFrame> out;
  for (size_t i = 0; i < frames.size(); ++i) {
    if ((family[i] == value) == equal) out.push_back(frames[i]);
  }
  return out;
}

// --family-holdout: for each family of an axis (lighting, mounting), the model trained (fit,
// Platt scaling and threshold) on the other families' frames only, replayed on the held-out
// family's validation frames at that threshold. The found share there is what a change of
// family costs: a TRAIN-only estimate of how the features generalise (TEST is never used).
void family_holdout(const TrainingFrames& tf, const VerifierTrainingOptions& to,
                    const HeadLocatorOptions& ho, const std::string& name) {
  double found_sum = 0, false_sum = 0, own_sum = 0;
  int folds = 0;
  std::cout << "| " << name << ": held-out family | held-in threshold | found | false heads / "
            << "frame | at its own threshold for the budget: found, false / frame |\n"
            << "|---|---|---|---|---|\n";
  for (int axis = 0; axis < 2; ++axis) {
    const auto& fit_f = axis == 0 ? tf.fit_lighting : tf.fit_mounting;
    const auto& val_f = axis == 0 ? tf.validation_lighting : tf.validation_mounting;
    std::vector<std::string> values = val_f;
    std::sort(values.begin(), values.end());
    values.erase(std::unique(values.begin(), values.end()), values.end());
    for (const std::string& v : values) {
      const HeadVerifier m =
          train_head_verifier(frames_where(tf.fit, fit_f, v, false),
                              frames_where(tf.validation, val_f, v, false), to, nullptr);
      const std::vector<VerifierFrame> held_out = frames_where(tf.validation, val_f, v, true);
      const VerifierReplay r = replay_verifier(held_out, m, m.threshold, ho);
      // The held-out family's own threshold for the budget (what the features can tell apart
      // there, calibration aside).
      VerifierReplay own = replay_verifier(held_out, m, 1.0, ho);
      double own_t = 1;
      for (int i = 1; i * to.threshold_step < 1 - 1e-9; ++i) {
        const VerifierReplay ri = replay_verifier(held_out, m, i * to.threshold_step, ho);
        if (ri.false_heads_per_frame() <= to.target_false_heads_per_frame) {
          own = ri;
          own_t = i * to.threshold_step;
          break;
        }
      }
      std::cout << "| " << v << " | " << significant(m.threshold) << " | "
                << percent(r.found_share()) << " of " << r.required << " | "
                << fixed(r.false_heads_per_frame(), 3) << " | " << significant(own_t) << ": "
                << percent(own.found_share()) << ", " << fixed(own.false_heads_per_frame(), 3)
                << " |\n";
      found_sum += r.found_share();
      false_sum += r.false_heads_per_frame();
      own_sum += own.found_share();
      ++folds;
    }
  }
  std::cout << "family holdout " << name << ": mean found " << percent(found_sum / folds)
            << ", mean false heads / frame " << fixed(false_sum / folds, 3)
            << ", mean found at each family's own threshold " << percent(own_sum / folds)
            << " over " << folds << " held-out families\n\n";
}

// One model of --train-verifier from the measured frames: the fit, the threshold check, the file.
void train_one_verifier(const WorkcellArgs& args, const HeadLocatorOptions& ho,
                        const SceneRanges& ranges, const TrainingFrames& tf,
                        const WorkcellArgs::Variant& variant, int offered, int required) {
  VerifierTrainingOptions to;
  to.target_false_heads_per_frame = args.target_false_heads;
  to.features = variant.features;
  to.excluded = variant.excluded;
  std::string excluded_list;
  for (const std::string& e : variant.excluded)
    excluded_list += (excluded_list.empty() ? "" : ",") + e;
  std::cout << "\n== model " << variant.out << ": "
            << (variant.features ? std::to_string(variant.features) : std::string("all"))
            << " features" << (excluded_list.empty() ? "" : ", excluded " + excluded_list) << "\n";
  VerifierTrainingSummary sum;
  HeadVerifier model = train_head_verifier(tf.fit, tf.validation, to, &sum);
  // The threshold check: the validation frames chose the threshold from a few false heads (9 in
  // 450 frames at 0.02 a frame), so the budget is checked on TRAIN scenes of their own and the
  // threshold raised, step by step, until it holds there too.
  std::string check_line = "none";
  if (args.check_scenes > 0) {
    check_line = check_threshold(args, model, "validation's", ho, tf.check, to.threshold_step);
    std::cout << "threshold check: " << check_line << "\n";
  }
  const std::vector<VerifierFrame>& validation = tf.validation;
  sum.validation = replay_verifier(validation, model, model.threshold, ho);
  // The threshold is train_head_verifier's (the budget on all validation frames, the floors
  // mixed as above); printed for each floor: the lowest threshold meeting the budget on its
  // frames alone.
  const char* floor_names[4] = {"rig floor", "fitted floor", "no floor", "rig floor, 30% holes"};
  std::string per_floor;
  for (int c = 0; c < 4; ++c) {
    std::vector<VerifierFrame> subset;
    for (size_t i = 0; i < validation.size(); ++i) {
      if (static_cast<int>(tf.validation_floor[i]) == c) subset.push_back(validation[i]);
    }
    double t = 1;
    const int steps = static_cast<int>(std::floor((1 - 1e-9) / to.threshold_step));
    for (int i = 1; i <= steps; ++i) {
      if (replay_verifier(subset, model, i * to.threshold_step, ho).false_heads_per_frame() <=
          to.target_false_heads_per_frame) {
        t = i * to.threshold_step;
        break;
      }
    }
    per_floor += std::string(c ? "; " : "") + floor_names[c] + " " + significant(t) + " (" +
                 std::to_string(subset.size()) + " frames)";
  }
  std::cout << "budget met on one floor's frames from threshold: " << per_floor << "; chosen "
            << significant(model.threshold) << "\n";
  std::string per_floor_replay;
  for (int c = 0; c < 4; ++c) {
    std::vector<VerifierFrame> subset;
    for (size_t i = 0; i < validation.size(); ++i) {
      if (static_cast<int>(tf.validation_floor[i]) == c) subset.push_back(validation[i]);
    }
    const VerifierReplay r = replay_verifier(subset, model, model.threshold, ho);
    per_floor_replay += std::string(c ? "; " : "") + floor_names[c] + " " +
                        std::to_string(r.found) + " of " + std::to_string(r.required) + " found, " +
                        std::to_string(r.false_heads) + " false heads in " +
                        std::to_string(r.frames) + " frames";
  }
  const auto seeds = [&](std::uint64_t a, int n) {
    return std::to_string(a) + ".." + std::to_string(a + static_cast<std::uint64_t>(n) - 1);
  };
  std::string skin_name = args.skin_model;
  const std::string src = std::string(HEADLOC_SOURCE_DIR) + "/";
  if (skin_name.rfind(src, 0) == 0) skin_name = skin_name.substr(src.size());
  model.provenance["command"] =
      "head_eval --workcell --train-verifier --out " +
      std::filesystem::path(variant.out).filename().string() + " --scenes " +
      std::to_string(args.scenes) + " --validation-scenes " +
      std::to_string(args.validation_scenes) + " --first-seed " + std::to_string(args.first_seed) +
      " --check-scenes " + std::to_string(args.check_scenes) + " --check-first-seed " +
      std::to_string(args.check_first_seed) + " --target-false-heads " +
      significant(args.target_false_heads) +
      (args.auto_disparity
           ? " --max-disparity auto"
           : (args.max_disparity > 0 ? " --max-disparity " + std::to_string(args.max_disparity)
                                     : std::string())) +
      (variant.features ? " --verifier-features " + std::to_string(variant.features)
                        : std::string()) +
      (excluded_list.empty() ? std::string() : " --exclude-features " + excluded_list) +
      mix_provenance(args.mix) +
      (args.train_sensor_effects > 0
           ? " --train-sensor-effects " + significant(args.train_sensor_effects) +
                 (args.train_sensor_effects_exact_rig ? ":exact-rig" : "")
           : std::string());
  model.provenance["excluded_features"] = excluded_list.empty() ? "none" : excluded_list;
  model.provenance["disparity_range"] =
      ranges.describe() + " for the fit, the validation and the threshold check";
  model.provenance["threshold_check"] = check_line;
  model.provenance["domain"] = "TRAIN (lib/testing workcell_scene.h); TEST never used";
  model.provenance["fit_seeds"] = seeds(args.first_seed, args.scenes);
  model.provenance["validation_seeds"] =
      seeds(args.first_seed + static_cast<std::uint64_t>(args.scenes), args.validation_scenes);
  model.provenance["skin_model"] = skin_name;
  model.provenance["search_score_threshold"] = significant(ho.score_threshold) + " (skin pass), " +
                                               significant(ho.depth_only_score_threshold) +
                                               " (depth-only pass)";
  model.provenance["centre_front_window_m"] = significant(ho.centre_front_window_m);
  model.provenance["search_offered"] = std::to_string(offered) + " of " + std::to_string(required) +
                                       " visible heads have a candidate within 10 cm";
  model.provenance["configuration"] =
      "LocatePipelineOptions::workcell_defaults, one head per person off (the monitor's)";
  model.provenance["floor"] =
      "every scene with the rig's floor; scene k mod 4 = 1 also with none in the rig (fitted by "
      "the locator), k mod 4 = 3 also with none at all (no floor in view / the fit refused), k mod "
      "4 = 2 also with 30% of the measured disparities dropped at random";
  model.provenance["threshold_by_floor"] =
      "the lowest meeting the budget on one floor's validation frames: " + per_floor;
  model.provenance["validation_by_floor"] = per_floor_replay + " (replayed)";
  model.provenance["labels"] =
      "head: centre within 10 cm of a true head centre; not a head: farther than 25 cm from all";
  model.provenance["fit_samples"] = std::to_string(sum.positives) + " heads, " +
                                    std::to_string(sum.negatives) + " not heads, " +
                                    std::to_string(sum.left_out) + " left out (10-25 cm)";
  model.provenance["newton_iterations"] = std::to_string(sum.iterations);
  model.provenance["validation_at_threshold"] =
      std::to_string(sum.validation.found) + " of " + std::to_string(sum.validation.required) +
      " visible heads found, " + std::to_string(sum.validation.false_heads) + " false heads in " +
      std::to_string(sum.validation.frames) + " frames (replayed)";
  // The trade-off on the validation frames (replayed), for docs/head.md.
  std::cout << "| threshold | validation found | false heads / frame |\n|---|---|---|\n";
  for (double t : {0.3, 0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95}) {
    const VerifierReplay r = replay_verifier(validation, model, t, ho);
    std::cout << "| " << significant(t) << " | " << percent(r.found_share()) << " of " << r.required
              << " | " << fixed(r.false_heads_per_frame(), 3) << " |\n";
  }
  write_head_verifier(variant.out, model);
  std::cout << "wrote " << variant.out << ": threshold " << significant(model.threshold) << ", "
            << model.provenance["fit_samples"] << "; validation "
            << model.provenance["validation_at_threshold"] << "\n";
  if (args.family_holdout) family_holdout(tf, to, ho, variant.out);
}

int train_verifier(const WorkcellArgs& args, HeadLocatorOptions ho, const LocatePipelineOptions& po,
                   const SyntheticTextures& tex, const HeadLibrary& lib) {
  ho.decision = HeadDecision::kMeasureOnly;
  SceneRanges ranges(args, po, ho);
  std::cout << "disparity range: " << ranges.describe() << "\n";
  const SkinClassifier skin(read_skin_model(args.skin_model), po.skin);
  const WorkcellDomainSpec spec = workcell_domain(WorkcellDomain::kTrain);
  // Every model's options first: a bad feature name ends the run before the frames are measured.
  std::vector<WorkcellArgs::Variant> variants = {
      {args.out, args.verifier_features, args.excluded_features}};
  variants.insert(variants.end(), args.variants.begin(), args.variants.end());
  for (const auto& v : variants) {
    VerifierTrainingOptions to;
    to.features = v.features;
    to.excluded = v.excluded;
    to.validate();
  }
  TrainingFrames tf;
  const int total = args.scenes + args.validation_scenes;
  std::array<int, 1 + kWorkcellMixKindCount> mixed_scenes{};  // as before, then per kind
  int effect_scenes = 0;                                      // --train-sensor-effects
  for (int k = 0; k < total; ++k) {
    const std::uint64_t seed = args.first_seed + static_cast<std::uint64_t>(k);
    const int mix = training_mix_kind(seed, args.mix);
    WorkcellDomainSpec mixed = spec;
    WorkcellSceneOptions so;
    const WorkcellPlace mix_places[] = {WorkcellPlace::kOpen, WorkcellPlace::kBorder,
                                        WorkcellPlace::kOpen, WorkcellPlace::kPillar,
                                        WorkcellPlace::kBeam, WorkcellPlace::kClutter};
    if (mix != 0 && mix != 2) mixed.places = {mix_places[mix]};
    if (mix == 2) so.min_head_depth_m = 0.7, so.max_head_depth_m = 2.0;
    mixed_scenes[mix] += 1;
    const WorkcellScene ws = random_workcell_scene(mixed, k, seed, tex, lib, so);
    SyntheticScene scene = render_scene(ws.options, tex);
    if (training_sensor_effects(seed, args.train_sensor_effects)) {
      apply_realistic_effects(scene, seed, {true, args.train_sensor_effects_exact_rig, ""});
      ++effect_scenes;
    }
    std::vector<TrainingFloor> floors = {TrainingFloor::kRig};
    if (training_floor(k) != TrainingFloor::kRig) floors.push_back(training_floor(k));
    for (TrainingFloor fl : floors) {
      const bool in_fit = k < args.scenes;
      (in_fit ? tf.fit : tf.validation).push_back(measure_frame(scene, fl, ho, ranges, skin));
      (in_fit ? tf.fit_lighting : tf.validation_lighting).push_back(ws.lighting);
      (in_fit ? tf.fit_mounting : tf.validation_mounting).push_back(ws.mounting);
      if (!in_fit) tf.validation_floor.push_back(fl);
    }
    std::cerr << "\rscene " << k + 1 << " of " << total << std::flush;
  }
  std::cerr << "\n";
  if (!args.mix.empty()) {
    std::cout << "training mix: " << mixed_scenes[0] << " scenes as before";
    for (int i = 0; i < kWorkcellMixKindCount; ++i) {
      if (args.mix.shares[i] > 0)
        std::cout << ", " << mixed_scenes[1 + i] << " " << kWorkcellMixKinds[i];
    }
    std::cout << "\n";
  }
  if (args.train_sensor_effects > 0) {
    std::cout << "training sensor effects: " << effect_scenes << " of " << total
              << " scenes through realistic_sensor_effects\n";
  }
  // How many visible heads the search offers at all (the verifier can only keep those).
  int required = 0, offered = 0, candidates = 0;
  for (const auto* set : {&tf.fit, &tf.validation}) {
    for (const VerifierFrame& f : *set) {
      required += static_cast<int>(f.required.size());
      candidates += static_cast<int>(f.candidates.size());
      for (int t : f.required) {
        offered += std::any_of(f.candidates.begin(), f.candidates.end(),
                               [&](const VerifierCandidate& c) { return c.truth == t; });
      }
    }
  }
  std::cout << "search: " << candidates << " measured candidates in "
            << tf.fit.size() + tf.validation.size() << " frames of " << total << " scenes; "
            << offered << " of " << required << " visible heads have a candidate within 10 cm\n";
  if (args.check_scenes > 0) tf.check = check_frames(args, ho, ranges, skin, tex, lib);
  for (const auto& v : variants) train_one_verifier(args, ho, ranges, tf, v, offered, required);
  return 0;
}

// --losses: the stage at which a visible head that was not found was lost. Stages, in the order
// a candidate meets them:
//   no window      no measured candidate within 10 cm even with both search thresholds at 0.20
//   below search   a candidate within 10 cm only at 0.20 (its window scored under the threshold)
//   centre off     a candidate within 25 cm but none within 10 cm at the search threshold
//   suppressed     a candidate within 10 cm when every candidate is measured, none verified in the
//                  run: skipped because it overlapped an accepted head (NMS), or past the 400 cap
//   verifier       a verified candidate within 10 cm, p below the threshold (or a hand cut)
//   inside         rejected as inside an accepted head
// The measure-only runs are the same locator with HeadDecision::kMeasureOnly: every candidate that
// reaches verification is measured (and none accepted, so none suppressed).
enum class LossStage {
  kFound,
  kVerifier,
  kInside,
  kSuppressed,
  kCentreOff,
  kBelowSearch,
  kNoWindow
};
constexpr int kLossStages = 7;
const char* loss_name(LossStage s) {
  static const char* names[kLossStages] = {"found",      "verifier",     "inside",   "suppressed",
                                           "centre off", "below search", "no window"};
  return names[static_cast<int>(s)];
}

struct LossTally {
  std::array<int, kLossStages> n{};
  int heads = 0;
  std::vector<double> best_p;  // of the verifier losses: the best p within 10 cm
};

struct FrameLossInput {
  const SyntheticScene* scene = nullptr;
  const HeadLocatorResult* run = nullptr;           // the evaluated run (keep_rejected)
  const HeadLocatorResult* measured = nullptr;      // measure-only at the search thresholds
  const HeadLocatorResult* measured_low = nullptr;  // measure-only at 0.20
  const HeadMatchResult* match = nullptr;
};

bool any_within(const std::vector<HeadDetection>& ds, const cv::Vec3d& c, double r,
                const char* rejected_by = nullptr) {
  return std::any_of(ds.begin(), ds.end(), [&](const HeadDetection& d) {
    return cv::norm(d.center_left - c) <= r &&
           (rejected_by == nullptr || std::strcmp(d.rejected_by, rejected_by) == 0);
  });
}

LossStage loss_stage(const FrameLossInput& f, int truth, const HeadVerifier* verifier,
                     double* best_p) {
  const auto& found = f.match->truth_of_detection;
  if (std::find(found.begin(), found.end(), truth) != found.end()) return LossStage::kFound;
  const cv::Vec3d c = f.scene->heads[static_cast<size_t>(truth)].center_left;
  *best_p = -1;
  if (verifier) {
    for (const HeadDetection& d : f.measured->rejected) {
      if (cv::norm(d.center_left - c) <= 0.10)
        *best_p = std::max(*best_p, verifier->probability(d));
    }
  }
  if (any_within(f.run->rejected, c, 0.10, "inside")) return LossStage::kInside;
  for (const HeadDetection& d : f.run->rejected) {
    if (cv::norm(d.center_left - c) <= 0.10 && std::strcmp(d.rejected_by, "inside") != 0) {
      return LossStage::kVerifier;
    }
  }
  // An accepted detection within 10 cm that the matcher gave to another head also counts here.
  if (any_within(f.measured->rejected, c, 0.10) || any_within(f.run->heads, c, 0.10)) {
    return LossStage::kSuppressed;
  }
  if (any_within(f.measured->rejected, c, 0.25)) return LossStage::kCentreOff;
  if (any_within(f.measured_low->rejected, c, 0.10)) return LossStage::kBelowSearch;
  return LossStage::kNoWindow;
}

// --losses: what a false head (a detection matching no visible head) lies on: "near a head"
// when within 25 cm of a true head centre (a misplaced centre), else the most frequent truth
// label in the central half of its box (a body, a neck, a hand, a box or machine, a wall, the
// floor, a poster, a head that is not required).
std::string false_head_kind(const SyntheticScene& scene, const HeadDetection& d) {
  for (const SyntheticHead& h : scene.heads) {
    if (cv::norm(h.center_left - d.center_left) <= 0.25) return "near a head (10-25 cm)";
  }
  const cv::Rect c = cv::Rect(d.box.x + d.box.width / 4, d.box.y + d.box.height / 4,
                              std::max(1, d.box.width / 2), std::max(1, d.box.height / 2)) &
                     cv::Rect({0, 0}, scene.labels.size());
  std::array<int, 9> n{};
  for (int v = c.y; v < c.br().y; ++v) {
    for (int u = c.x; u < c.br().x; ++u) {
      const int k = static_cast<int>(label_kind(scene.labels.at<std::uint16_t>(v, u)));
      if (k > 0 && k < 9) ++n[static_cast<size_t>(k)];
    }
  }
  const auto best = std::max_element(n.begin() + 1, n.end());
  if (*best == 0) return "nothing";
  static const char* names[9] = {"",       "floor",  "wall", "box or machine",
                                 "poster", "a head", "neck", "body of a person",
                                 "hand"};
  return names[best - n.begin()];
}

// HEAD_EVAL_DUMP=1 with --losses: the best candidate of every visible head to stderr (tuning).
void dump_best(const FrameLossInput& f, int truth, const HeadVerifier* verifier, LossStage stage,
               const std::string& pose) {
  const cv::Vec3d c = f.scene->heads[static_cast<size_t>(truth)].center_left;
  if (verifier) {
    const HeadDetection* best = nullptr;
    double bp = -1;
    for (const HeadDetection& d : f.measured->rejected) {
      const double p = verifier->probability(d);
      if (cv::norm(d.center_left - c) <= 0.10 && p > bp) bp = p, best = &d;
    }
    if (!best) {
      // Centre off / no window: where the truth is, and the nearest measured candidate (any
      // score) with its offset from the truth (x, y, z in cm) and its pixel centre.
      const SyntheticHead& h = f.scene->heads[static_cast<size_t>(truth)];
      const Rig& rig = f.scene->rig;
      const double u = rig.principal_point().x + rig.focal_px() * c[0] / c[2];
      const double v = rig.principal_point().y + rig.focal_px() * c[1] / c[2];
      const HeadDetection* near = nullptr;
      for (const HeadDetection& d : f.measured_low->rejected) {
        if (!near || cv::norm(d.center_left - c) < cv::norm(near->center_left - c)) near = &d;
      }
      std::cerr << "DUMP " << loss_name(stage) << " " << pose << " truth z " << c[2] << " px ("
                << std::lround(u) << "," << std::lround(v) << ") box " << h.box_left << " of "
                << f.scene->left.cols << "x" << f.scene->left.rows << " vis " << h.visible_fraction
                << " d " << rig.focal_px() * rig.baseline_m() / c[2];
      if (near) {
        const cv::Vec3d e = (near->center_left - c) * 100.0;
        std::cerr << " nearest off (" << std::lround(e[0]) << "," << std::lround(e[1]) << ","
                  << std::lround(e[2]) << ") cm box " << near->box << " s " << near->score << " do "
                  << near->depth_only;
      }
      std::cerr << "\n";
    }
    if (best) {
      const HeadDetection& d = *best;
      std::cerr << "DUMP " << loss_name(stage) << " " << pose << " " << d.center_left[2] << " C "
                << d.correlation << " P " << d.skin_share << " do " << d.depth_only << " rel "
                << d.relief_m * 100 << " t " << d.relief_t << " brel " << d.relief_block_m * 100
                << " bt " << d.relief_block_t << " wr " << d.width_ratio << " side " << d.side_fill
                << " above " << d.above_fill << " below " << d.below_fill << " level "
                << d.level_share << " h " << d.height_m << " spread " << d.depth_spread_m
                << " mfill " << d.measured_fill << " p " << bp << "\n";
    }
  }
}

void print_loss_table(const std::string& title, const std::map<std::string, LossTally>& rows) {
  std::cout << "| " << title << " | visible heads";
  for (int s = 0; s < kLossStages; ++s) std::cout << " | " << loss_name(static_cast<LossStage>(s));
  std::cout << " | verifier losses: median best p |\n|---";
  for (int s = 0; s <= kLossStages + 1; ++s) std::cout << "|---";
  std::cout << "|\n";
  for (const auto& [name, t] : rows) {
    std::cout << "| " << name << " | " << t.heads;
    for (int s = 0; s < kLossStages; ++s) {
      std::cout << " | " << t.n[static_cast<size_t>(s)] << " ("
                << (t.heads ? percent(static_cast<double>(t.n[static_cast<size_t>(s)]) / t.heads)
                            : "-")
                << ")";
    }
    std::cout << " | " << (t.best_p.empty() ? "-" : fixed(median(t.best_p), 3)) << " |\n";
  }
  std::cout << "\n";
}

}  // namespace

// --disparity-study: over the visible heads' pixels of the scenes, the share each engine variant
// measures and its bad-1px among them, against the scene's true disparity (what the verifier's
// measured_fill and relief read).
void disparity_study(const WorkcellArgs& args, const LocatePipelineOptions& po,
                     const SyntheticTextures& tex, const HeadLibrary& lib) {
  struct Variant {
    std::string name;
    std::function<void(DisparityOptions&)> set;
  };
  const std::vector<Variant> variants = {
      {"block 9 (before 2026-12-25)",
       [](DisparityOptions& d) { d.block = 9, d.presmooth_sigma = 0; }},
      {"block 9, no speckle filter",
       [](DisparityOptions& d) { d.block = 9, d.presmooth_sigma = 0, d.speckle_size = 0; }},
      {"block 9, no left-right check",
       [](DisparityOptions& d) { d.block = 9, d.presmooth_sigma = 0, d.left_right_check = false; }},
      {"block 9, prefilter_shift 0",
       [](DisparityOptions& d) { d.block = 9, d.presmooth_sigma = 0, d.prefilter_shift = 0; }},
      {"block 9, presmooth 1", [](DisparityOptions& d) { d.block = 9, d.presmooth_sigma = 1; }},
      {"block 9, presmooth 1.5", [](DisparityOptions& d) { d.block = 9, d.presmooth_sigma = 1.5; }},
      {"block 11", [](DisparityOptions& d) { d.block = 11, d.presmooth_sigma = 0; }},
      {"block 13", [](DisparityOptions& d) { d.block = 13, d.presmooth_sigma = 0; }},
      {"block 11, presmooth 1", [](DisparityOptions& d) { d.block = 11, d.presmooth_sigma = 1; }},
      {"block 13, presmooth 1", [](DisparityOptions& d) { d.block = 13, d.presmooth_sigma = 1; }},
      {"block 11, presmooth 1.5",
       [](DisparityOptions& d) { d.block = 11, d.presmooth_sigma = 1.5; }},
  };

  std::vector<double> measured(variants.size()), bad(variants.size()), conf(variants.size()),
      conf_bad(variants.size());
  double total_px = 0;
  const WorkcellDomainSpec spec = workcell_domain(args.domains[0]);
  for (int k = 0; k < args.scenes; ++k) {
    const std::uint64_t seed = args.first_seed + static_cast<std::uint64_t>(k);
    const WorkcellScene ws = random_workcell_scene(spec, k, seed, tex, lib, args.scene_options);
    SyntheticScene scene = render_scene(ws.options, tex);
    if (args.eval_effects.on) apply_realistic_effects(scene, seed, args.eval_effects);
    cv::Mat heads = cv::Mat::zeros(scene.labels.size(), CV_8U);
    for (size_t i = 0; i < scene.heads.size(); ++i) {
      const SyntheticHead& h = scene.heads[i];
      if (!h.in_image || h.visible_fraction < 0.5) continue;
      heads |= scene.labels == make_label(SyntheticLabel::kHead, static_cast<int>(i));
    }
    // The true disparity on the visible heads only (+inf elsewhere: not scored).
    cv::Mat truth(scene.disparity.size(), CV_32FC1,
                  cv::Scalar(static_cast<double>(kInvalidDisparity)));
    scene.disparity.copyTo(truth, heads);
    // Pixels taken and bad-1px among them, as counts (score_disparity gives shares of known).
    const auto add = [](const DisparityScore& sc, double& taken, double& wrong) {
      const double n = sc.coverage * static_cast<double>(sc.known);
      taken += n;
      wrong += sc.bad1_measured * n;
    };
    for (size_t v = 0; v < variants.size(); ++v) {
      DisparityOptions d = po.disparity;
      d.max_disparity = max_disparity_for_rig(scene.rig, 0.8);
      variants[v].set(d);
      DisparityEngine engine(d);
      const DisparityResult& r = engine.compute(scene.left, scene.right);
      const DisparityScore all = score_disparity(r.measured, r.valid, truth);
      add(all, measured[v], bad[v]);
      add(score_disparity(r.measured, r.confident, truth), conf[v], conf_bad[v]);
      if (v == 0) total_px += static_cast<double>(all.known);
    }
    std::cerr << "\rscene " << k + 1 << " of " << args.scenes << std::flush;
  }
  std::cerr << "\n";
  std::cout << "| variant | head pixels measured | bad-1px of measured | confident | bad-1px of "
               "confident |\n|---|---|---|---|---|\n";
  for (size_t v = 0; v < variants.size(); ++v) {
    std::cout << "| " << variants[v].name << " | " << percent(measured[v] / total_px) << " | "
              << percent(bad[v] / std::max(1.0, measured[v])) << " | "
              << percent(conf[v] / total_px) << " | "
              << percent(conf_bad[v] / std::max(1.0, conf[v])) << " |\n";
  }
}

int workcell_eval(int argc, char** argv) {
  try {
    const WorkcellArgs args = parse_workcell_args(argc, argv);
    const SyntheticTextures tex =
        load_workcell_textures(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces");
    const HeadLibrary lib =
        load_head_library(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/heads");
    // The monitor's configuration (apps/headloc-monitor/head_perception.cc): workcell defaults,
    // one head per person off.
    LocatePipelineOptions po = LocatePipelineOptions::workcell_defaults();
    if (args.max_disparity > 0) po.disparity.max_disparity = args.max_disparity;
    if (args.disparity_presmooth >= 0)
      po.disparity.presmooth_sigma = static_cast<float>(args.disparity_presmooth);
    if (args.block > 0) po.disparity.block = args.block;
    po.validate();
    if (args.disparity_study) {
      disparity_study(args, po, tex, lib);
      return 0;
    }
    if (args.centre_front_window_m >= 0) po.head.centre_front_window_m = args.centre_front_window_m;
    if (args.border_centre) po.head.border_centre = true;
    if (args.threshold > -2) {
      po.head.score_threshold = args.threshold;  // both search passes
      po.head.depth_only_score_threshold = args.threshold;
    }
    HeadLocatorOptions ho = head_options_for(po.head, po.disparity);
    ho.same_person_radius_m = 0;
    if (args.hand_cuts) ho.decision = HeadDecision::kHandCuts;
    if (!args.verifier.empty()) {
      ho.verifier = std::make_shared<const HeadVerifier>(read_head_verifier(args.verifier));
    }
    ho.verifier_threshold = args.verifier_threshold;
    if (args.train) return train_verifier(args, ho, po, tex, lib);
    if (!args.recheck.empty()) return recheck_verifier(args, ho, po, tex, lib);
    if (!args.band_in.empty()) return band_thresholds(args, ho, po, tex, lib);
    ho.validate();  // names a missing verifier
    std::cout << "decision: "
              << (ho.decision == HeadDecision::kHandCuts
                      ? std::string("hand-set cuts (reference path)")
                      : "verifier " +
                            (args.verifier.empty() ? std::string("(shipped)") : args.verifier) +
                            ", threshold " +
                            (ho.verifier_threshold < 0 && ho.verifier->banded()
                                 ? "s by depth band " + band_line(ho.verifier->band_upper_depth_m,
                                                                  ho.verifier->band_thresholds)
                                 : significant(ho.verifier_threshold >= 0
                                                   ? ho.verifier_threshold
                                                   : ho.verifier->threshold)))
              << "\n\n";
    if (args.losses) ho.keep_rejected = true;  // decides nothing: the rejected are listed
    SceneRanges ranges(args, po, ho);
    // --losses: the same locator measuring every candidate, at the search thresholds and at 0.20.
    HeadLocatorOptions measure_ho = ho, low_ho = ho;
    measure_ho.decision = low_ho.decision = HeadDecision::kMeasureOnly;
    low_ho.score_threshold = low_ho.depth_only_score_threshold = 0.20;
    const HeadVerifier* loss_verifier =
        ho.decision == HeadDecision::kVerifier ? ho.verifier.get() : nullptr;
    std::cout << "disparity range: " << ranges.describe() << "\n\n";
    const SkinClassifier skin(read_skin_model(args.skin_model), po.skin);
    std::vector<double> render_ms, locate_ms;
    for (WorkcellDomain dom : args.domains) {
      WorkcellDomainSpec spec = workcell_domain(dom);
      if (!args.places.empty()) spec.places = args.places;
      std::map<std::string, std::map<std::string, Tally>> tables;
      std::map<std::string, std::map<std::string, LossTally>> loss_tables;
      int capped_frames = 0;  // measure-only runs with 400 candidates (the search's cap)
      std::map<std::string, int> false_kinds;              // --losses: what the false heads lie on
      std::vector<double> skin_scores, depth_only_scores;  // of the found visible heads
      for (int k = 0; k < args.scenes; ++k) {
        const std::uint64_t seed = args.first_seed + static_cast<std::uint64_t>(k);
        const WorkcellScene ws = random_workcell_scene(spec, k, seed, tex, lib, args.scene_options);
        SyntheticScene scene = render_scene(ws.options, tex);
        render_ms.push_back(scene.render_ms);
        // What a webcam pair delivers after our rectification; the truth is the ideal scene's.
        if (args.eval_effects.on) apply_realistic_effects(scene, seed, args.eval_effects);
        if (args.presmooth > 0) {
          cv::GaussianBlur(scene.left, scene.left, {0, 0}, args.presmooth);
          cv::GaussianBlur(scene.right, scene.right, {0, 0}, args.presmooth);
        }
        Stopwatch w;
        HeadLocator locator(scene.rig, ranges.head_options(scene.rig));
        // As the monitor's pipeline: verification on the measured pixels (the validity mask).
        const DisparityResult& dr = ranges.engine(scene.rig).compute(scene.left, scene.right);
        cv::Mat mask;
        skin.classify(scene.left, mask);
        const HeadLocatorResult r =
            locator.locate(scene.left, dr.disparity, mask, scene.right, dr.valid);
        locate_ms.push_back(w.elapsed_ms());
        std::vector<cv::Vec3d> centers;
        std::vector<cv::Rect> boxes;
        for (const HeadDetection& h : r.heads) {
          centers.push_back(h.center_left);
          boxes.push_back(h.box);
        }
        const HeadMatchResult m = match_heads(scene, centers, boxes);
        // A looser match: how many misses are a detection off by 10-25 cm (a centre bias)?
        const HeadMatchResult m25 = match_heads(scene, centers, boxes, {0.25, 0.5});
        HeadLocatorResult measured, measured_low;
        if (args.losses) {
          HeadLocatorOptions o1 = measure_ho, o2 = low_ho;
          o1.unreliable_left_px = o2.unreliable_left_px =
              ranges.head_options(scene.rig).unreliable_left_px;
          measured = HeadLocator(scene.rig, o1)
                         .locate(scene.left, dr.disparity, mask, scene.right, dr.valid);
          measured_low = HeadLocator(scene.rig, o2)
                             .locate(scene.left, dr.disparity, mask, scene.right, dr.valid);
          capped_frames += measured.rejected.size() + measured.rejections.no_depth >= 400;
        }
        const FrameLossInput loss_in{&scene, &r, &measured, &measured_low, &m};
        if (args.losses) {
          for (size_t j = 0; j < r.heads.size(); ++j) {
            if (m.truth_of_detection[j] < 0) ++false_kinds[false_head_kind(scene, r.heads[j])];
          }
        }
        if (!args.write_scenes.empty()) {
          cv::Mat img = draw_heads(scene.left, r.heads);
          for (const SyntheticHead& h : scene.heads)
            cv::rectangle(img, h.box_left, {255, 0, 255}, 1);
          std::filesystem::create_directories(args.write_scenes);
          save_image(std::filesystem::path(args.write_scenes) /
                         (std::string(to_string(dom)) + "_" + std::to_string(seed) + ".png"),
                     img);
        }
        // Scene-level rows get frames, false heads and posters; head-level rows the heads.
        const std::vector<std::pair<std::string, std::string>> scene_rows = {
            {"all", "all"}, {"mounting", ws.mounting}, {"lighting", ws.lighting}};
        for (const auto& [table, row] : scene_rows) {
          Tally& t = tables[table][row];
          ++t.frames;
          t.false_heads += m.false_heads;
          t.posters += m.posters_visible;
          t.poster_hits += m.poster_hits;
        }
        for (size_t i = 0; i < scene.heads.size(); ++i) {
          const SyntheticHead& h = scene.heads[i];
          if (!h.in_image || h.visible_fraction < 0.5) continue;
          const auto hit = std::find(m.truth_of_detection.begin(), m.truth_of_detection.end(),
                                     static_cast<int>(i));
          const bool found = hit != m.truth_of_detection.end();
          if (found) {
            const HeadDetection& d =
                r.heads[static_cast<size_t>(hit - m.truth_of_detection.begin())];
            (d.depth_only ? depth_only_scores : skin_scores).push_back(d.score);
          }
          const bool found_25 =
              std::find(m25.truth_of_detection.begin(), m25.truth_of_detection.end(),
                        static_cast<int>(i)) != m25.truth_of_detection.end();
          const bool near = cv::norm(h.center_left) < 2.0;
          // Why a head is missed: how much of it the skin model calls skin.
          const cv::Mat head_px =
              scene.labels == make_label(SyntheticLabel::kHead, static_cast<int>(i));
          const double skin_share = static_cast<double>(cv::countNonZero(head_px & mask)) /
                                    std::max(1, cv::countNonZero(head_px));
          const SyntheticPerson& p = ws.options.people[i];
          const WorkcellPersonInfo& info = ws.info[i];
          const char* wear[3] = {"bare head", "cap", "hard hat"};
          const std::vector<std::pair<std::string, std::string>> rows = {
              {"all", "all"},
              {"mounting", ws.mounting},
              {"lighting", ws.lighting},
              {"place", to_string(info.place)},
              {"pose", to_string(p.pose)},
              {"distance", distance_band(cv::norm(h.center_left))},
              {"facing", info.facing},
              {"size", info.child ? "child" : "adult"},
              {"headwear", wear[static_cast<int>(p.headwear)]},
              {"skin tone", "Monk " + std::to_string(info.skin_tone)},
              {"right camera",
               right_camera_share(scene, static_cast<int>(i), po.disparity.block / 2) >= 0.5
                   ? "sees at least half of it"
                   : "sees less than half of it"}};
          double best_p = -1;
          const LossStage stage =
              args.losses ? loss_stage(loss_in, static_cast<int>(i), loss_verifier, &best_p)
                          : LossStage::kFound;
          if (args.losses && std::getenv("HEAD_EVAL_DUMP")) {
            dump_best(loss_in, static_cast<int>(i), loss_verifier, stage,
                      std::string(to_string(p.pose)) + " seed " + std::to_string(seed) + " head " +
                          std::to_string(i) + " " + ws.mounting + " " + to_string(info.place));
          }
          for (const auto& [table, row] : rows) {
            if (args.losses) {
              LossTally& lt = loss_tables[table][row];
              ++lt.heads;
              ++lt.n[static_cast<size_t>(stage)];
              if (stage == LossStage::kVerifier && best_p >= 0) lt.best_p.push_back(best_p);
            }
            Tally& t = tables[table][row];
            ++t.heads;
            t.found += found;
            t.found_25 += found_25;
            t.skin_share += skin_share;
            t.near += near;
            t.near_found += near && found;
          }
        }
      }
      std::cout << "## domain " << to_string(dom) << ": " << args.scenes << " scenes (seeds "
                << args.first_seed << ".." << args.first_seed + args.scenes - 1 << "), skin model "
                << args.skin_model;
      if (!args.places.empty()) std::cout << ", every person " << to_string(args.places[0]);
      if (args.sensor_effects != "none") std::cout << ", sensor effects " << args.sensor_effects;
      if (args.presmooth > 0) std::cout << ", presmooth " << args.presmooth << " px";
      if (args.disparity_presmooth >= 0)
        std::cout << ", disparity presmooth " << args.disparity_presmooth << " px";
      if (args.block > 0) std::cout << ", block " << args.block;
      if (args.scene_options.min_head_depth_m != WorkcellSceneOptions{}.min_head_depth_m ||
          args.scene_options.max_head_depth_m != WorkcellSceneOptions{}.max_head_depth_m) {
        std::cout << ", heads " << args.scene_options.min_head_depth_m << "-"
                  << args.scene_options.max_head_depth_m << " m away";
      }
      std::cout << "\n\n";
      for (const char* t : {"all", "mounting", "lighting", "place", "pose", "distance", "facing",
                            "size", "headwear", "skin tone", "right camera"}) {
        print_table(t, tables[t]);
      }
      if (args.losses) {
        std::cout << "### where the missed heads were lost (--losses)\n\n";
        for (const char* t : {"all", "distance", "pose", "mounting", "place", "facing", "size",
                              "headwear", "right camera"}) {
          print_loss_table(t, loss_tables[t]);
        }
        std::cout << "frames whose measure-only run reached the 400-candidate cap: "
                  << capped_frames << " of " << args.scenes << "\n\nfalse heads lie on:";
        for (const auto& [kind, n] : false_kinds) std::cout << " " << kind << " " << n << ";";
        std::cout << "\n\n";
      }
      std::cout << "found visible heads: " << skin_scores.size() << " by the skin-filtered search"
                << (skin_scores.empty() ? ""
                                        : " (median score " + fixed(median(skin_scores), 3) + ")")
                << ", " << depth_only_scores.size() << " by the depth-only search"
                << (depth_only_scores.empty()
                        ? ""
                        : " (median score " + fixed(median(depth_only_scores), 3) + ")")
                << "\n\n";
    }
    std::cout << "median ms per frame: render " << fixed(median(render_ms), 1)
              << " (both views, ground truth included), locate " << fixed(median(locate_ms), 1)
              << " (disparity + skin + heads)\n";
  } catch (const headloc::Error& e) {
    std::cerr << "head_eval: error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "head_eval: error: " << e.what() << "\n";
    return 2;
  }
  return 0;
}
