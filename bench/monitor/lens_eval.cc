// monitor-lens-eval: the partly-covered-lens check (lib/monitor lens_check.h) on rendered sequence
// families, frame by frame, without the rest of the monitor (docs/monitor.md, "A lens partly
// covered"). For every family and seed it renders every --every-th frame of a --seconds sequence
// (cached as PNG under --cache, so a second run with other thresholds is fast) and runs the check
// on the frame as rendered ("clean", or "family_cover" on a lens_covered fault frame) and, for
// frames of the other families, again with a random cover of its own drawn from the frame's seed
// (camera, share 0.05-0.45 of the image, centre, dark or bright, opacity 0.8-0.98, blur 5-40 px:
// lib/testing LensCoverEffect applied on top). One CSV line per judged pair goes to --csv. The
// check runs on the sequence rig's rectified grid, as the monitor runs it (--raw-grid 1: on the
// raw images' grid, as before 2026-12-25).
//
//   monitor-lens-eval --families walkin,flicker --seeds 1,2 --seconds 4 --every 6
//       --cache /tmp/lens_cache --csv out.csv [--texture-ratio R] [--dark-ratio R] [--min-share S]
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/monitor/lens_check.h"
#include "headloc/testing/sensor_effects.h"
#include "headloc/testing/sequence_families.h"

namespace fs = std::filesystem;
using namespace headloc;

namespace {

std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream in(s);
  for (std::string item; std::getline(in, item, ',');)
    if (!item.empty()) out.push_back(item);
  return out;
}

// Share of the image under the cover's alpha >= half its opacity (the formula of
// lib/testing sensor_effects.cc cover_alpha), for the report.
double covered_share(const LensCoverEffect& c, cv::Size size) {
  const double area = c.share * size.width * size.height;
  const double b = std::sqrt(area / (3.14159265358979 * c.aspect)), a = b * c.aspect;
  cv::Mat alpha = cv::Mat::zeros(size, CV_32F);
  cv::ellipse(alpha, cv::Point2d(c.center.x * size.width, c.center.y * size.height),
              cv::Size2d(a, b), 0, 0, 360, cv::Scalar(c.opacity), cv::FILLED, cv::LINE_AA);
  if (c.blur_px > 0) cv::GaussianBlur(alpha, alpha, cv::Size(), c.blur_px, c.blur_px);
  return cv::countNonZero(alpha >= 0.5 * c.opacity) / static_cast<double>(size.area());
}

double uniform(std::mt19937_64& rng, double lo, double hi) {
  return lo + (hi - lo) * static_cast<double>(rng() >> 11) * 0x1.0p-53;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::vector<std::string> families;
    for (const SequenceFamily& f : sequence_families()) families.push_back(f.name);
    std::vector<std::string> seeds = {"1"};
    double seconds = 4;
    int every = 6;
    std::string cache = "/tmp/lens_eval_cache", csv_path = "lens_eval.csv";
    LensCheckOptions o;
    bool realistic = false, raw_grid = false;
    for (int i = 1; i + 1 < argc; i += 2) {
      const std::string k = argv[i], v = argv[i + 1];
      if (k == "--families")
        families = split(v);
      else if (k == "--seeds")
        seeds = split(v);
      else if (k == "--seconds")
        seconds = std::stod(v);
      else if (k == "--every")
        every = std::stoi(v);
      else if (k == "--cache")
        cache = v;
      else if (k == "--csv")
        csv_path = v;
      else if (k == "--texture-ratio")
        o.texture_ratio = std::stod(v);
      else if (k == "--dark-ratio")
        o.dark_ratio = std::stod(v);
      else if (k == "--min-share")
        o.min_share = std::stod(v);
      else if (k == "--realistic")
        realistic = v == "1";
      else if (k == "--raw-grid")  // 1: the raw images' grid (before 2026-12-25), not the rig's
        raw_grid = v == "1";
      else if (k == "--tile-px")
        o.tile_px = std::stoi(v);
      else if (k == "--max-shift-px")
        o.max_shift_px = std::stoi(v);
      else
        throw std::runtime_error("unknown option " + k);
    }
    o.validate();
    const SyntheticTextures tex =
        load_synthetic_textures(fs::path(HEADLOC_SOURCE_DIR) / "data" / "faces");
    std::ofstream csv(csv_path);
    csv << "family,seed,frame,kind,camera,bright,share_set,share_covered,share_left,share_right,"
           "least_left,least_right,least_grey_left,least_grey_right,opacity,raised,ms\n";
    for (const std::string& family : families)
      for (const std::string& seed_text : seeds) {
        SequenceOptions so;
        so.family = family;
        so.seed = std::stoull(seed_text);
        so.seconds = seconds;
        so.realistic_sensor = realistic;
        const SequenceRenderer r(so, tex);
        const LensGrid grid = rectified_lens_grid(r.rig(), o.stride);  // as the monitor does
        std::string name = family;
        name += "-" + seed_text + "-" + std::to_string(static_cast<int>(seconds));
        if (realistic) name += "-realistic";
        const fs::path dir = fs::path(cache) / name;
        fs::create_directories(dir);
        for (int i = 0; i < r.frames(); i += every) {
          const fs::path lp = dir / (std::to_string(i) + "_l.png");
          const fs::path rp = dir / (std::to_string(i) + "_r.png");
          const fs::path fp = dir / (std::to_string(i) + "_fault");
          cv::Mat left, right;
          bool fault = false;
          if (fs::exists(lp) && fs::exists(rp)) {
            left = cv::imread(lp.string());
            right = cv::imread(rp.string());
            fault = fs::exists(fp);
          } else {
            const SequenceFrame f = r.render(i);
            left = f.left;
            right = f.right;
            fault = f.fault;
            cv::imwrite(lp.string(), left);
            cv::imwrite(rp.string(), right);
            if (fault) std::ofstream(fp) << "1\n";
          }
          auto judge = [&](const cv::Mat& l, const cv::Mat& rr, const std::string& kind,
                           const std::string& camera, int bright, double share_set,
                           double share_covered, double opacity) {
            const LensObstruction ob = find_lens_obstruction(l, rr, o, raw_grid ? nullptr : &grid);
            const bool raised = std::max(ob.share[0], ob.share[1]) >= o.min_share;
            csv << family << ',' << seed_text << ',' << i << ',' << kind << ',' << camera << ','
                << bright << ',' << share_set << ',' << share_covered << ',' << ob.share[0] << ','
                << ob.share[1] << ',' << ob.least_texture_ratio[0] << ','
                << ob.least_texture_ratio[1] << ',' << ob.least_grey_ratio[0] << ','
                << ob.least_grey_ratio[1] << ',' << opacity << ',' << raised << ',' << ob.time_ms
                << '\n';
          };
          const bool covered_family = fault && family == "lens_covered";
          judge(left, right, covered_family ? "family_cover" : "clean",
                covered_family ? "left" : "", 0, covered_family ? 0.33 : 0, 0,
                covered_family ? 0.95 : 0);
          if (family == "lens_covered" || family == "bumped") continue;
          std::mt19937_64 rng(so.seed * 1000003ULL + static_cast<std::uint64_t>(i) * 7919ULL +
                              std::hash<std::string>{}(family));
          SensorEffects e;
          e.frame_index = i;
          LensCoverEffect& c = e.cover;
          c.camera = rng() % 2 ? Camera::kRight : Camera::kLeft;
          c.share = uniform(rng, 0.05, 0.45);
          c.center = {uniform(rng, 0.15, 0.85), uniform(rng, 0.15, 0.85)};
          c.aspect = uniform(rng, 0.6, 2.0);
          c.opacity = uniform(rng, 0.8, 0.98);
          c.blur_px = uniform(rng, 5, 40);
          const bool bright = rng() % 2 == 1;
          if (bright) {
            const double g = uniform(rng, 140, 230);
            c.color = {g, g * 0.95, g * 0.9};
          }
          StereoPair ideal;
          ideal.left = left;
          ideal.right = right;
          const SensorEffectsResult covered = apply_sensor_effects(ideal, r.rig(), e, so.seed);
          judge(covered.left, covered.right, "random_cover",
                c.camera == Camera::kLeft ? "left" : "right", bright ? 1 : 0, c.share,
                covered_share(c, left.size()), c.opacity);
        }
        std::fprintf(stderr, "%s seed %s done\n", family.c_str(), seed_text.c_str());
      }
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "monitor-lens-eval: error: " << e.what() << "\n";
    return 1;
  }
}
