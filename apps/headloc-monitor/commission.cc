#include "commission.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <ostream>
#include <regex>
#include <sstream>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "headloc/calib/marker.h"
#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"
#include "headloc/core/floor_geometry.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/stereo/disparity_image.h"
#include "headloc/stereo/rectifier.h"

namespace headloc {

namespace fs = std::filesystem;

void CommissionOptions::validate() const {
  require_option(locate_hazard_marker >= -1, "--locate-hazard-marker",
                 std::to_string(locate_hazard_marker), "a marker id >= 0");
  if (locate_hazard_marker >= 0) {
    MarkerOptions mo;
    mo.dictionary = marker_dictionary;
    mo.side_m = marker_side_m;
    mo.validate();
    // The id must exist in the dictionary (draw_marker_picture checks it).
    draw_marker_picture(marker_dictionary, locate_hazard_marker, 16);
  }
  require_option(marker_frames >= 1 && marker_frames <= 1000, "--marker-frames",
                 std::to_string(marker_frames), "1..1000");
  require_option(max_spread_m > 0, "--marker-max-spread", fixed(max_spread_m, 3), "> 0 metres");
}

FloorFitOptions background_floor_fit_options() {
  FloorFitOptions o;
  // A commissioning fit must see a good part of the floor, not a patch between machines: at
  // least 3 m2 of it and a fifth of the view (the head locator's own fit asks 1 m2 and 10%).
  o.min_area_m2 = 3.0;
  o.min_inlier_share = 0.2;
  o.iterations = 1000;
  return o;
}

namespace {

std::string plane_text(const cv::Vec4d& p) {
  std::string s = "[";
  s += fixed(p[0], 6);
  s += ", ";
  s += fixed(p[1], 6);
  s += ", ";
  s += fixed(p[2], 6);
  s += ", ";
  s += fixed(p[3], 4);
  s += "]";
  return s;
}

double percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  const auto k = static_cast<size_t>(std::clamp(q, 0.0, 1.0) * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

}  // namespace

BackgroundFloor fit_background_floor(const Rig& rig, const BackgroundModel& background,
                                     const FloorFitOptions& options) {
  BackgroundFloor b;
  cv::Mat full;
  cv::resize(background.disparity, full, rig.image_size, 0, 0, cv::INTER_NEAREST);
  b.fit = fit_floor(rig, full, options);
  const double f = rig.focal_px(), base = rig.baseline_m();
  const cv::Point2d c = rig.principal_point();
  std::vector<double> distances;
  const cv::Mat& d = background.disparity;
  for (int v = 0; v < d.rows; ++v) {
    for (int u = 0; u < d.cols; ++u) {
      const float disp = d.at<float>(v, u);
      if (!std::isfinite(disp) || disp <= 0) continue;
      ++b.samples;
      if (!b.fit.plane) continue;
      const double z = f * base / static_cast<double>(disp);
      const cv::Vec3d p((u * background.stride - c.x) * z / f,
                        (v * background.stride - c.y) * z / f, z);
      const cv::Vec4d& pl = *b.fit.plane;
      const cv::Vec3d n(pl[0], pl[1], pl[2]);
      const double e = n.dot(p) + pl[3];
      if (std::abs(e) >= options.tolerance_m) continue;
      ++b.floor_samples;
      const cv::Vec3d on_floor = p - e * n, foot = -pl[3] * n;
      distances.push_back(cv::norm(on_floor - foot));
    }
  }
  b.floor_share = b.samples > 0 ? static_cast<double>(b.floor_samples) / b.samples : 0.0;
  b.nearest_floor_m = percentile(distances, 0.02);
  b.farthest_floor_m = percentile(distances, 0.98);
  return b;
}

cv::Mat draw_background_picture(const Rig& rig, const BackgroundModel& background,
                                const cv::Mat& left_rectified) {
  cv::Mat full;
  cv::resize(background.disparity, full, rig.image_size, 0, 0, cv::INTER_NEAREST);
  float max_d = 0;
  for (int y = 0; y < background.disparity.rows; ++y) {
    const float* d = background.disparity.ptr<float>(y);
    for (int x = 0; x < background.disparity.cols; ++x)
      if (std::isfinite(d[x])) max_d = std::max(max_d, d[x]);
  }
  const float scale = std::max(1.0f, std::ceil(max_d));
  cv::Mat map = colorize_disparity(full, scale);
  const double font = std::max(0.5, rig.image_size.width / 1280.0);
  const std::string label = "learned background from " + std::to_string(background.frames) +
                            " frames: disparity 0-" + fixed(static_cast<double>(scale), 0) +
                            " px, black: unknown";
  cv::putText(map, label, cv::Point(10, static_cast<int>(30 * font)), cv::FONT_HERSHEY_SIMPLEX,
              font, cv::Scalar(255, 255, 255), 2, cv::LINE_AA);
  if (left_rectified.empty()) return map;
  cv::Mat left = left_rectified;
  if (left.channels() == 1) cv::cvtColor(left, left, cv::COLOR_GRAY2BGR);
  if (left.size() != map.size()) cv::resize(left, left, map.size());
  cv::Mat both;
  cv::hconcat(left, map, both);
  return both;
}

bool propose_background_floor(const CommissionOptions& options, const MonitorConfig& config,
                              const Rig& rig, const BackgroundModel& background,
                              const cv::Mat& left_rectified, EventLog* events, std::ostream& out) {
  const BackgroundFloor b = fit_background_floor(rig, background);
  if (!options.floor_picture.empty() && !left_rectified.empty()) {
    cv::Mat picture = left_rectified.clone();
    if (picture.channels() == 1) cv::cvtColor(picture, picture, cv::COLOR_GRAY2BGR);
    if (b.fit.plane) draw_floor_grid(picture, rig, *b.fit.plane, 0.5, 8.0);
    save_image(options.floor_picture, picture);
  }
  if (!b.fit.plane) {
    out << "floor: not fitted from the background: " << b.fit.refused << " (" << b.fit.inliers
        << " of " << b.fit.points << " sampled points on the best plane, "
        << fixed(b.fit.area_m2, 1) << " m2). Measure it with the chessboard lying on the floor: "
        << "headloc-calibrate --rig " << config.rig.string()
        << " --floor-left L --floor-right R --board COLSxROWS --square M (docs/commissioning.md)\n";
    if (events)
      events->log(0, "floor_refused",
                  nlohmann::ordered_json{{"source", "background"}, {"reason", b.fit.refused}});
    if (options.write_floor)
      throw Error("--write-floor: the floor was not fitted from the background: " + b.fit.refused);
    return false;
  }
  const cv::Vec4d plane = *b.fit.plane;
  out << "floor fitted from the background: floor_plane " << plane_text(plane) << ", camera height "
      << fixed(plane[3], 3) << " m, pitch " << fixed(plane_tilt_deg(plane), 2) << " deg\n"
      << "floor coverage: " << b.floor_samples << " of " << b.samples << " background points ("
      << fixed(100.0 * b.floor_share, 1) << "%) on it, " << fixed(b.fit.area_m2, 1)
      << " m2, seen from " << fixed(b.nearest_floor_m, 2) << " to " << fixed(b.farthest_floor_m, 2)
      << " m from the camera's foot (nothing nearer is seen on the floor)\n";
  const std::optional<cv::Vec4d> existing =
      config.floor_plane ? config.floor_plane : rig.floor_plane;
  if (existing)
    out << "the " << (config.floor_plane ? "config's" : "rig's") << " floor differs by "
        << fixed(plane_angle_deg(plane, *existing), 2) << " deg and "
        << fixed(1000 * (plane[3] - (*existing)[3]), 0) << " mm in height\n";
  const bool write = options.write_floor || !existing;
  if (write) {
    write_rig_floor(config.rig, plane, true);
    out << "wrote floor_plane and camera_height into " << config.rig.string()
        << " (the previous file kept as " << config.rig.string() << ".bak)\n";
    if (config.floor_plane)
      out << "note: the config's floor_plane overrides the rig's; remove it from "
          << config.file.string() << " to use the new floor\n";
  } else {
    out << "not written (the " << (config.floor_plane ? "config" : "rig")
        << " has a floor; --write-floor writes this one into the rig). As a config line:\n"
        << "floor_plane: " << plane_text(plane) << "\n";
  }
  if (events)
    events->log(0, "floor_fitted",
                nlohmann::ordered_json{{"source", "background"},
                                       {"floor_plane", {plane[0], plane[1], plane[2], plane[3]}},
                                       {"floor_share", round_to(b.floor_share, 3)},
                                       {"area_m2", round_to(b.fit.area_m2, 3)},
                                       {"nearest_floor_m", round_to(b.nearest_floor_m, 3)},
                                       {"written", write}});
  return true;
}

std::string replace_config_hazard(const std::string& text, const cv::Vec3d& h,
                                  const std::string& comment) {
  const std::string line = "hazard: [" + fixed(h[0], 4) + ", " + fixed(h[1], 4) + ", " +
                           fixed(h[2], 4) + "]" + (comment.empty() ? "" : "  # " + comment);
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  static const std::regex hazard_key(R"(^hazard\s*:(.*)$)");
  static const std::regex list_item(R"(^\s+-.*$)");
  static const std::regex empty_value(R"(^\s*(#.*)?$)");
  std::string result;
  bool replaced = false;
  for (size_t i = 0; i < lines.size(); ++i) {
    std::smatch m;
    if (!replaced && std::regex_match(lines[i], m, hazard_key)) {
      result += line + "\n";
      replaced = true;
      // A block list (`hazard:` then `  - x` lines): its items go too.
      if (std::regex_match(m[1].str(), empty_value))
        while (i + 1 < lines.size() && std::regex_match(lines[i + 1], list_item)) ++i;
      continue;
    }
    result += lines[i] + "\n";
  }
  if (!replaced) result += line + "\n";
  return result;
}

MonitorConfig write_config_text(const fs::path& config_file, const std::string& text,
                                const std::function<void(const MonitorConfig&)>& check) {
  MonitorConfig parsed = parse_monitor_config(text, config_file);
  if (check) check(parsed);
  std::error_code ec;
  fs::copy_file(config_file, fs::path(config_file.string() + ".bak"),
                fs::copy_options::overwrite_existing, ec);
  if (ec) throw FileError(config_file.string() + ".bak", "cannot keep the backup: " + ec.message());
  write_text_atomic(config_file, text);
  return parsed;
}

void write_config_hazard(const fs::path& config_file, const cv::Vec3d& hazard_left,
                         const std::string& comment) {
  std::ifstream in(config_file, std::ios::binary);
  if (!in) throw FileError(config_file, "cannot be read");
  const std::string old_text((std::istreambuf_iterator<char>(in)), {});
  const std::string text = replace_config_hazard(old_text, hazard_left, comment);
  write_config_text(config_file, text, [&](const MonitorConfig& check) {
    if (cv::norm(check.hazard_left - hazard_left) > 1e-3)
      throw FileError(config_file, "the hazard written did not read back (a second 'hazard' key?)");
  });
}

cv::Vec3d locate_hazard_from_marker(const CommissionOptions& options, const MonitorConfig& config,
                                    const Rig& rig, FrameSource& source, EventLog* events,
                                    std::ostream& out) {
  MarkerOptions mo;
  mo.dictionary = options.marker_dictionary;
  mo.side_m = options.marker_side_m;
  const Rectifier rectifier(rig);
  std::vector<cv::Vec3d> centres;
  std::vector<double> sides;
  std::string last_refusal = "no frame was read";
  int frames = 0;
  cv::Mat left, right;
  int timeouts = 0;
  // Up to three times the frames asked for: a few frames without the marker (a person walking
  // past) are skipped.
  while (static_cast<int>(centres.size()) < options.marker_frames &&
         frames < 3 * options.marker_frames) {
    FrameRead r = source.read(std::chrono::milliseconds(1000));
    if (r.status == ReadStatus::kTimeout) {
      if (++timeouts >= 10) throw Error("locating the marker: no frame for 10 s");
      continue;
    }
    if (r.status == ReadStatus::kLost)
      throw Error("camera lost while locating the marker: " + r.message);
    if (r.status == ReadStatus::kEnd) break;
    ++frames;
    if (!r.frame.damage.empty()) continue;
    rectifier.rectify(r.frame.left, r.frame.right, left, right);
    const MarkerLocation m = locate_marker(rig, left, right, options.locate_hazard_marker, mo);
    if (!m.ok) {
      last_refusal = m.refused;
      continue;
    }
    centres.push_back(m.center_left);
    sides.push_back(m.side_m);
  }
  if (centres.empty())
    throw Error("--locate-hazard-marker " + std::to_string(options.locate_hazard_marker) +
                ": not located in " + std::to_string(frames) + " frames: " + last_refusal);
  cv::Vec3d mean(0, 0, 0);
  for (const cv::Vec3d& c : centres) mean += c;
  mean *= 1.0 / static_cast<double>(centres.size());
  double spread = 0, side = 0;
  for (const cv::Vec3d& c : centres) spread = std::max(spread, cv::norm(c - mean));
  for (double s : sides) side += s / static_cast<double>(sides.size());
  if (spread > options.max_spread_m)
    throw Error("--locate-hazard-marker " + std::to_string(options.locate_hazard_marker) +
                ": the " + std::to_string(centres.size()) + " frames' locations spread " +
                fixed(spread * 1000, 1) + " mm (at most " + fixed(options.max_spread_m * 1000, 0) +
                "): the marker or the cameras moved; nothing written");
  const cv::Vec3d previous = config.hazard_left;
  const std::string comment =
      "ArUco marker " + std::to_string(options.locate_hazard_marker) + " (" +
      options.marker_dictionary + "), " + std::to_string(centres.size()) + " frames, spread " +
      fixed(spread * 1000, 1) + " mm (headloc-monitor --locate-hazard-marker)";
  write_config_hazard(config.file, mean, comment);
  out << "hazard located: marker " << options.locate_hazard_marker << " in " << centres.size()
      << " of " << frames << " frames, at [" << fixed(mean[0], 4) << ", " << fixed(mean[1], 4)
      << ", " << fixed(mean[2], 4) << "] m (left rectified frame), " << fixed(cv::norm(mean), 2)
      << " m from the camera; frames within " << fixed(spread * 1000, 1) << " mm; side "
      << fixed(side * 1000, 0) << " mm\n"
      << "wrote hazard into " << config.file.string() << " (was [" << fixed(previous[0], 4) << ", "
      << fixed(previous[1], 4) << ", " << fixed(previous[2], 4) << "]; previous file kept as "
      << config.file.string() << ".bak)\n";
  if (events)
    events->log(0, "hazard_located",
                nlohmann::ordered_json{
                    {"marker", options.locate_hazard_marker},
                    {"dictionary", options.marker_dictionary},
                    {"hazard", {round_to(mean[0], 4), round_to(mean[1], 4), round_to(mean[2], 4)}},
                    {"previous", {previous[0], previous[1], previous[2]}},
                    {"frames", centres.size()},
                    {"spread_m", round_to(spread, 4)},
                    {"side_m", round_to(side, 4)},
                    {"config", config.file.string()}});
  return mean;
}

}  // namespace headloc
