// What real-camera effects do to our stack: rendered scenes (lib/testing) with and without each
// effect of sensor_effects.h, through the SAD disparity (lib/stereo) and the whole `headloc
// locate` pipeline (LocatePipeline, workcell defaults, the pair taken as rectified). Prints a
// Markdown table: heads found within 10 cm, heads within 2 m of the camera found, false heads per
// frame, posters taken for heads, the disparity's measured share and its bad-1px rate on measured
// pixels (against the true disparity), and the cost of the effects per frame (both views: median
// wall time, and median CPU time of the process, which a loaded machine does not inflate).
//
//   sensor_effects_eval [--scenes N] [--first-seed S] [--skin-model MODEL] [--only NAME]
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <iostream>
#include <string>
#include <vector>

#include <sys/resource.h>

#include <opencv2/imgproc.hpp>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/stats.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/skin/skin_model.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/head_truth.h"
#include "headloc/testing/sensor_effects.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {
namespace {

struct Condition {
  std::string name;  // short, for --only and the table
  std::string what;  // the parameters, for the table
  // The effects for a scene seed (most ignore it; the realistic preset draws from it).
  std::function<SensorEffects(std::uint64_t)> effects;
  bool moving_people = false;  // motion blur and rolling shutter only on the people
};

SensorEffects lens_with_error(double rot_deg, double offset_px) {
  SensorEffects e;
  e.lens.enabled = true;
  e.lens.rotation_error_deg = {rot_deg, rot_deg, rot_deg};
  e.lens.vertical_offset_px = offset_px;
  return e;
}

std::vector<Condition> conditions() {
  std::vector<Condition> c;
  const auto same_for_all = [](const SensorEffects& e) { return [e](std::uint64_t) { return e; }; };
  c.push_back({"none", "the generator's pair (Gaussian noise sigma 1.5)", same_for_all({})});
  c.push_back({"lens", "k1 -0.25, k2 0.08, p 5e-4, rectified with the true calibration",
               same_for_all(lens_with_error(0, 0))});
  c.push_back({"lens+rig", "the same, rig off by 0.05 deg per axis and 0.3 px",
               same_for_all(lens_with_error(0.05, 0.3))});
  c.push_back({"lens+rig-max", "the same, rig off by 0.1 deg per axis and 0.5 px",
               same_for_all(lens_with_error(0.1, 0.5))});
  SensorEffects part = lens_with_error(0, 0.5);
  c.push_back({"rig-dy0.5", "lens, rig off only by 0.5 px vertically", same_for_all(part)});
  for (const auto& [name, axis] :
       {std::pair{"rig-pitch0.1", 0}, std::pair{"rig-yaw0.1", 1}, std::pair{"rig-roll0.1", 2}}) {
    part = lens_with_error(0, 0);
    part.lens.rotation_error_deg[axis] = 0.1;
    c.push_back({name,
                 "lens, rig off only by 0.1 deg about the " + std::string(1, "xyz"[axis]) + " axis",
                 same_for_all(part)});
  }
  SensorEffects cams;
  cams.right_camera.gain = 1.2;
  cams.right_camera.exposure = 0.9;
  cams.right_camera.white_balance = {1.08, 1.0, 0.92};
  cams.left_camera.vignetting = 0.3;
  cams.right_camera.vignetting = 0.4;
  c.push_back({"cameras", "right gain 1.2, exposure 0.9, WB B+8% R-8%; vignetting 0.3 / 0.4",
               same_for_all(cams)});
  SensorEffects blur;
  blur.motion_blur.length_px = 4;
  c.push_back({"blur-people", "people blurred 4 px horizontally (walking, 10 ms exposure)",
               same_for_all(blur), true});
  SensorEffects rs;
  rs.rolling_shutter.readout_ms = 30;
  rs.rolling_shutter.velocity_px_s = {300, 0};
  c.push_back({"shutter-people", "rolling shutter 30 ms readout, people moving 300 px/s",
               same_for_all(rs), true});
  SensorEffects shake;
  shake.motion_blur.length_px = 3;
  shake.motion_blur.angle_deg = 30;
  shake.rolling_shutter.readout_ms = 30;
  shake.rolling_shutter.velocity_px_s = {100, 50};
  c.push_back({"shake", "whole image: blur 3 px at 30 deg, shutter 30 ms at (100, 50) px/s",
               same_for_all(shake)});
  SensorEffects noise;
  noise.noise.shot = 0.3;
  noise.noise.read_sigma = 2.0;
  c.push_back({"noise", "shot 0.3, read 2 (linear levels at gain 1)", same_for_all(noise)});
  SensorEffects dim = noise;
  for (CameraResponse* cam : {&dim.left_camera, &dim.right_camera}) {
    cam->exposure = 0.4;
    cam->gain = 2.5;
  }
  c.push_back(
      {"noise-dim", "the same noise, exposure 0.4 and gain 2.5 (a dim cell)", same_for_all(dim)});
  SensorEffects bayer;
  bayer.bayer = true;
  c.push_back({"bayer", "mosaic + bilinear demosaic (COLOR_BayerBG2BGR)", same_for_all(bayer)});
  SensorEffects jpeg;
  jpeg.jpeg_quality = 80;
  c.push_back({"jpeg80", "JPEG quality 80", same_for_all(jpeg)});
  jpeg.jpeg_quality = 50;
  c.push_back({"jpeg50", "JPEG quality 50", same_for_all(jpeg)});
  for (const double step : {-0.4, 0.4}) {
    SensorEffects light;
    light.lighting.step_frame = 0;
    light.lighting.step = step;
    c.push_back({step < 0 ? "light-40" : "light+40",
                 std::string("light step ") + (step < 0 ? "-40%" : "+40%") + " (both cameras)",
                 same_for_all(light)});
  }
  c.push_back({"flicker", "100 Hz, depth 0.5, exposure 5 ms, readout 30 ms (bands); frame seed%3",
               [](std::uint64_t seed) {
                 SensorEffects e;
                 e.lighting.flicker_depth = 0.5;
                 e.lighting.exposure_ms = 5;
                 e.rolling_shutter.readout_ms = 30;
                 e.frame_index = static_cast<int>(seed % 3);
                 return e;
               }});
  SensorEffects cover;
  cover.cover.share = 0.2;
  c.push_back({"cover", "right lens 20% covered (bottom left, blurred)", same_for_all(cover)});
  for (const auto& [name, axis, deg] : {std::tuple{"bump-pitch0.5", cv::Vec3d(1, 0, 0), 0.5},
                                        std::tuple{"bump-yaw1", cv::Vec3d(0, 1, 0), 1.0},
                                        std::tuple{"bump-roll1", cv::Vec3d(0, 0, 1), 1.0}}) {
    SensorEffects bump;
    bump.bump.from_frame = 0;
    bump.bump.axis = axis;
    bump.bump.angle_deg = deg;
    c.push_back({name, "right camera turned " + fixed(deg, 1) + " deg", same_for_all(bump)});
  }
  c.push_back({"all",
               "realistic_sensor_effects(seed): every camera effect above at webcam strength",
               [](std::uint64_t seed) { return realistic_sensor_effects(seed); }, true});
  c.push_back({"all-exact-rig", "the same with the rig's rotation error and row offset at 0",
               [](std::uint64_t seed) {
                 SensorEffects e = realistic_sensor_effects(seed);
                 e.lens.rotation_error_deg = {0, 0, 0};
                 e.lens.vertical_offset_px = 0;
                 return e;
               },
               true});
  return c;
}

// People's pixels: the left label map, and the same pixels moved by their true disparity.
void people_masks(const SyntheticScene& s, cv::Mat& left, cv::Mat& right) {
  left = cv::Mat::zeros(s.labels.size(), CV_8UC1);
  right = cv::Mat::zeros(s.labels.size(), CV_8UC1);
  for (int v = 0; v < s.labels.rows; ++v) {
    for (int u = 0; u < s.labels.cols; ++u) {
      const SyntheticLabel k = label_kind(s.labels.at<std::uint16_t>(v, u));
      if (k != SyntheticLabel::kHead && k != SyntheticLabel::kNeck && k != SyntheticLabel::kBody &&
          k != SyntheticLabel::kHand) {
        continue;
      }
      left.at<std::uint8_t>(v, u) = 255;
      const float d = s.disparity.at<float>(v, u);
      const int ur = static_cast<int>(std::lround(u - d));
      if (std::isfinite(d) && ur >= 0) right.at<std::uint8_t>(v, ur) = 255;
    }
  }
  cv::morphologyEx(right, right, cv::MORPH_CLOSE, cv::Mat::ones(3, 3, CV_8U));
}

// CPU time of the process (all threads: OpenCV's pool included), ms: what the effects cost without
// the wait for a core on a loaded machine.
double process_cpu_ms() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) * 1e3 +
         static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) / 1e3;
}

struct Tally {
  HeadMatchResult match;
  int found_25cm = 0;  // visible heads found within 25 cm (detected, depth off by up to 25 cm)
  int near_total = 0, near_found = 0;  // visible heads within 2 m of the camera
  double measured = 0, bad = 0, judged = 0;
  std::vector<double> effect_ms, effect_cpu_ms;
};

void score(const SyntheticScene& s, const LocateResult& r, const DisparityResult& d, float max_d,
           Tally& t) {
  std::vector<cv::Vec3d> centers;
  std::vector<cv::Rect> boxes;
  for (const HeadDetection& h : r.heads.heads) {
    centers.push_back(h.center_left);
    boxes.push_back(h.box);
  }
  const HeadMatchResult m = match_heads(s, centers, boxes);
  for (size_t i = 0; i < s.heads.size(); ++i) {
    const SyntheticHead& h = s.heads[i];
    if (!h.in_image || h.visible_fraction < 0.5 || cv::norm(h.center_left) > 2.0) continue;
    ++t.near_total;
    t.near_found += std::count(m.truth_of_detection.begin(), m.truth_of_detection.end(),
                               static_cast<int>(i)) > 0;
  }
  t.match += m;
  t.found_25cm += match_heads(s, centers, boxes, {0.25, 0.5}).found;
  t.measured += d.measured_coverage;
  // bad-1px on the measured pixels whose truth is inside the search range.
  for (int v = 0; v < d.measured.rows; ++v) {
    const float* md = d.measured.ptr<float>(v);
    const float* td = s.disparity.ptr<float>(v);
    for (int u = 0; u < d.measured.cols; ++u) {
      if (!std::isfinite(md[u]) || !std::isfinite(td[u]) || td[u] >= max_d) continue;
      t.judged += 1;
      t.bad += std::abs(md[u] - td[u]) > 1.0f;
    }
  }
}

int run(int argc, char** argv) {
  int scenes = 60;
  std::uint64_t first_seed = 5000;
  std::string skin_path =
      (std::filesystem::path(HEADLOC_SOURCE_DIR) / "models/skin_workcell.yml").string();
  std::string only;
  app::po::options_description desc("sensor_effects_eval options");
  desc.add_options()("help,h", "show this help")(
      "scenes", app::po::value(&scenes)->default_value(scenes), "random scenes (head_eval's)")(
      "first-seed", app::po::value(&first_seed)->default_value(first_seed),
      "seed of the first scene (5000.. are the held-out seeds of docs/head.md)")(
      "skin-model", app::po::value(&skin_path)->default_value(skin_path), "skin model")(
      "only", app::po::value(&only), "run only the condition of this name (and none)");
  app::po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm,
                               "sensor_effects_eval [--scenes N] [--first-seed S] "
                               "[--skin-model MODEL] [--only NAME]")) {
    return 0;
  }
  require_option(scenes >= 1 && scenes <= 100000, "--scenes", std::to_string(scenes), "1..100000");
  std::vector<Condition> conds = conditions();
  if (!only.empty()) {
    std::erase_if(conds, [&](const Condition& c) { return c.name != only && c.name != "none"; });
    require_option(conds.size() >= 2 || only == "none", "--only", only,
                   "a condition name of the table");
  }
  const SyntheticTextures tex =
      load_synthetic_textures(std::filesystem::path(HEADLOC_SOURCE_DIR) / "data/faces");
  RandomSceneOptions ro;
  ro.min_posters = 1;  // as head_eval
  LocatePipelineOptions lo = LocatePipelineOptions::workcell_defaults();
  lo.rectify = false;
  const SkinModel skin = read_skin_model(skin_path);
  DisparityEngine engine(lo.disparity);
  std::unique_ptr<LocatePipeline> pipeline;
  std::vector<Tally> tally(conds.size());
  std::vector<double> render_ms;
  for (int k = 0; k < scenes; ++k) {
    const std::uint64_t seed = first_seed + static_cast<std::uint64_t>(k);
    const SyntheticScene s = render_scene(random_scene_options(ro, seed, tex), tex);
    render_ms.push_back(s.render_ms);
    if (!pipeline) pipeline = std::make_unique<LocatePipeline>(s.rig, skin, lo);
    StereoPair pair{s.left, s.right, {}, {}};
    cv::Mat moving_left, moving_right;
    people_masks(s, moving_left, moving_right);
    for (size_t c = 0; c < conds.size(); ++c) {
      pair.moving_left = conds[c].moving_people ? moving_left : cv::Mat();
      pair.moving_right = conds[c].moving_people ? moving_right : cv::Mat();
      const SensorEffects effects = conds[c].effects(seed);
      const double cpu0 = process_cpu_ms();
      const SensorEffectsResult e = apply_sensor_effects(pair, s.rig, effects, seed);
      tally[c].effect_cpu_ms.push_back(process_cpu_ms() - cpu0);
      tally[c].effect_ms.push_back(e.ms);
      const LocateResult& r = pipeline->run(e.left, e.right);
      score(s, r, engine.compute(e.left, e.right), static_cast<float>(lo.disparity.max_disparity),
            tally[c]);
    }
  }
  std::cout << "scenes " << scenes << " (seeds " << first_seed << ".."
            << first_seed + static_cast<std::uint64_t>(scenes) - 1 << "), skin " << skin_path
            << ", LocatePipeline workcell defaults (max disparity " << lo.disparity.max_disparity
            << ", block " << lo.disparity.block << "), median render "
            << fixed(median(render_ms), 1) << " ms per pair\n\n";
  std::cout << "| condition | parameters | found (10 cm) | found (25 cm) | within 2 m found | "
               "centre error median | false heads / frame | posters taken | disparity measured | "
               "bad-1px of measured | effects ms (wall / CPU) |\n"
               "|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (size_t c = 0; c < conds.size(); ++c) {
    const Tally& t = tally[c];
    const HeadMatchResult& m = t.match;
    const double heads = std::max(1.0, 1.0 * m.truth_heads);
    std::cout << "| " << conds[c].name << " | " << conds[c].what << " | " << m.found << "/"
              << m.truth_heads << " = " << percent(m.found / heads) << " | "
              << percent(t.found_25cm / heads) << " | " << t.near_found << "/" << t.near_total
              << " | " << fixed(100 * median(m.center_errors_m), 1) << " cm | "
              << fixed(m.false_heads / static_cast<double>(scenes), 3) << " | " << m.poster_hits
              << " | " << percent(t.measured / scenes) << " | "
              << percent(t.bad / std::max(1.0, t.judged)) << " | " << fixed(median(t.effect_ms), 1)
              << " / " << fixed(median(t.effect_cpu_ms), 1) << " |\n";
  }
  return 0;
}

}  // namespace
}  // namespace headloc

int main(int argc, char** argv) {
  try {
    return headloc::run(argc, argv);
  } catch (const headloc::Error& e) {
    std::cerr << "sensor_effects_eval: error: " << e.what() << "\n";
    return 1;
  }
}
