#include "headloc/monitor/coverage.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <ostream>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/timer.h"

namespace headloc {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr long kMaxCells = 2000L * 2000L;  // a 200 m square at 0.1 m: a zone typed wrongly

struct Projection {
  double u = 0, v = 0, u_right = 0, v_right = 0;
  bool in_front = false;
};

Projection project(const Rig& rig, const cv::Vec3d& p) {
  Projection pr;
  const cv::Vec4d ph(p[0], p[1], p[2], 1.0);
  const cv::Vec3d a = rig.P1 * ph, b = rig.P2 * ph;
  if (!(p[2] > 0 && a[2] > 0 && b[2] > 0)) return pr;
  pr.in_front = true;
  pr.u = a[0] / a[2];
  pr.v = a[1] / a[2];
  pr.u_right = b[0] / b[2];
  pr.v_right = b[1] / b[2];
  return pr;
}

}  // namespace

void CoverageOptions::validate() const {
  require_option(std::isfinite(cell_m) && cell_m >= 0.02 && cell_m <= 1.0, "coverage.cell_m",
                 significant(cell_m), "[0.02, 1] metres");
  require_option(std::isfinite(margin_m) && margin_m >= 0 && margin_m <= 10, "coverage.margin_m",
                 significant(margin_m), "[0, 10] metres");
  require_option(!heights_m.empty() && heights_m.size() <= 8, "coverage.heights_m",
                 std::to_string(heights_m.size()) + " heights", "1 to 8 heights");
  for (double h : heights_m)
    require_option(std::isfinite(h) && h > 0 && h <= 3, "coverage.heights_m", significant(h),
                   "heights in (0, 3] metres");
  require_option(max_disparity >= 1 && max_disparity <= 1024, "coverage.max_disparity",
                 std::to_string(max_disparity), "1..1024");
  require_option(block >= 3 && block <= 15 && block % 2 == 1, "coverage.block",
                 std::to_string(block), "odd, 3..15");
  require_option(edge_margin_px >= 0 && edge_margin_px <= 1000, "coverage.edge_margin_px",
                 std::to_string(edge_margin_px), "0..1000 pixels");
  require_option(std::isfinite(occlusion_tolerance_m) && occlusion_tolerance_m > 0 &&
                     occlusion_tolerance_m <= 2,
                 "coverage.occlusion_tolerance_m", significant(occlusion_tolerance_m),
                 "(0, 2] metres");
}

void CoverageCheckOptions::validate() const {
  require_option(std::isfinite(max_uncovered_stop_share) && max_uncovered_stop_share >= 0 &&
                     max_uncovered_stop_share <= 1,
                 "coverage.max_uncovered_stop_share", significant(max_uncovered_stop_share),
                 "a share in [0, 1]");
  require_option(std::isfinite(check_height_m) && check_height_m > 0 && check_height_m <= 3,
                 "coverage.check_height_m", significant(check_height_m), "(0, 3] metres");
}

std::string_view to_string(CellView view) {
  switch (view) {
    case CellView::kSeen:
      return "seen";
    case CellView::kOutOfView:
      return "out of view";
    case CellView::kTooNear:
      return "too near";
    case CellView::kHiddenLeft:
      return "hidden (left view)";
    case CellView::kHiddenRight:
      return "hidden (right view)";
    case CellView::kUnknown:
      return "unknown background";
  }
  return "?";
}

char view_code(CellView view) {
  switch (view) {
    case CellView::kSeen:
      return 's';
    case CellView::kOutOfView:
      return 'o';
    case CellView::kTooNear:
      return 'n';
    case CellView::kHiddenLeft:
      return 'l';
    case CellView::kHiddenRight:
      return 'r';
    case CellView::kUnknown:
      return 'u';
  }
  return '?';
}

std::ostream& operator<<(std::ostream& os, CellView view) { return os << to_string(view); }

CellView image_view_of(const Rig& rig, const CoverageOptions& o, const cv::Vec3d& p_left) {
  const Projection pr = project(rig, p_left);
  if (!pr.in_front) return CellView::kOutOfView;
  const int r_px = o.block / 2 + o.edge_margin_px;  // B / 2 rounds down
  const double r = r_px;
  const double w = rig.image_size.width, h = rig.image_size.height;
  // Pixel index round(x) in [r, size - 1 - r]: x in [r - 0.5, size - r - 0.5).
  const auto inside = [r](double x, double size) { return x >= r - 0.5 && x < size - r - 0.5; };
  if (!(inside(pr.u, w) && inside(pr.v, h) && inside(pr.u_right, w) && inside(pr.v_right, h)))
    return CellView::kOutOfView;
  if (pr.u - pr.u_right > o.max_disparity - 1 + 0.5) return CellView::kTooNear;
  return CellView::kSeen;
}

CoverageView::CoverageView(const Rig& rig, const BackgroundModel* background,
                           const CoverageOptions& options)
    : rig_(rig), options_(options) {
  options_.validate();
  if (!background) return;
  if (background->image_size != rig.image_size || background->disparity.empty() ||
      background->disparity.type() != CV_32F || background->stride < 1)
    throw Error("coverage: the background (" + std::to_string(background->image_size.width) + "x" +
                std::to_string(background->image_size.height) + ") is not for the rig's " +
                std::to_string(rig.image_size.width) + "x" + std::to_string(rig.image_size.height) +
                " images");
  stride_ = background->stride;
  const double fb = rig.focal_px() * rig.baseline_m();
  depth_.create(background->disparity.size(), CV_64F);
  for (int i = 0; i < depth_.rows; ++i)
    for (int j = 0; j < depth_.cols; ++j) {
      const float d = background->disparity.at<float>(i, j);
      // d <= 0: as far as the engine can tell (known, hides nothing).
      depth_.at<double>(i, j) = !std::isfinite(d) ? kNaN
                                : d > 0           ? fb / static_cast<double>(d)
                                                  : std::numeric_limits<double>::max();
    }
}

CellView CoverageView::classify(const cv::Vec3d& p) const {
  const CellView g = image_view_of(rig_, options_, p);
  if (g != CellView::kSeen || depth_.empty()) return g;
  const Projection pr = project(rig_, p);
  const double tol = options_.occlusion_tolerance_m;
  const double s = stride_;
  const int i = std::clamp(static_cast<int>(std::lround(pr.v / s)), 0, depth_.rows - 1);
  const double z = p[2];
  // The four sampling points around P's pixel: the nearest surface among them (at a silhouette
  // the stricter side).
  const int i0 = std::clamp(static_cast<int>(std::floor(pr.v / s)), 0, depth_.rows - 1);
  const int j0 = std::clamp(static_cast<int>(std::floor(pr.u / s)), 0, depth_.cols - 1);
  for (int ii = i0; ii <= std::min(i0 + 1, depth_.rows - 1); ++ii)
    for (int jj = j0; jj <= std::min(j0 + 1, depth_.cols - 1); ++jj) {
      const double z_bg = depth_.at<double>(ii, jj);
      if (std::isnan(z_bg)) return CellView::kUnknown;
      if (z_bg < z - tol) return CellView::kHiddenLeft;
    }
  // The right camera's ray to P crosses left column x at disparity x - u_right (same row).
  const double fb = rig_.focal_px() * rig_.baseline_m();
  const double x_max = pr.u_right + options_.max_disparity - 1;
  const auto* row = depth_.ptr<double>(i);
  for (int jj = static_cast<int>(std::floor(pr.u / s)) + 1; jj < depth_.cols && jj * s <= x_max;
       ++jj) {
    const double x = jj * s;
    if (x <= pr.u) continue;
    const double delta = x - pr.u_right;
    if (delta <= 0) continue;
    const double z_ray = fb / delta, z_surface = row[jj];
    if (std::isnan(z_surface)) continue;  // unknown there: nothing to hide it with
    if (z_surface < z_ray - tol) return CellView::kHiddenRight;
  }
  return CellView::kSeen;
}

cv::Vec2d CoverageMap::cell_center(int row, int col) const {
  // x0_m - col0 cell_m is exactly 0 on compute_coverage's grids: the centre then depends on the
  // cell's index from the hazard only, not on where this grid starts.
  return {(col0 + col + 0.5) * cell_m + (x0_m - col0 * cell_m),
          (row0 + row + 0.5) * cell_m + (y0_m - row0 * cell_m)};
}

cv::Vec3d CoverageMap::point_left(int height, int row, int col) const {
  const FloorFrame frame(floor, hazard_left);
  return frame.to_left(cell_center(row, col)) +
         heights_m[static_cast<size_t>(height)] * frame.normal();
}

CellView CoverageMap::view(int height, int row, int col) const {
  return static_cast<CellView>(views[static_cast<size_t>(height)].at<std::uint8_t>(row, col));
}

int CoverageMap::height_index(double height_m) const {
  for (size_t i = 0; i < heights_m.size(); ++i)
    if (std::abs(heights_m[i] - height_m) < 1e-3) return static_cast<int>(i);
  return -1;
}

CoverageMap compute_coverage(const Rig& rig, const cv::Vec4d& floor, const cv::Vec3d& hazard_left,
                             const std::vector<Zone>& zones, const BackgroundModel* background,
                             const CoverageOptions& options) {
  Stopwatch watch;
  const CoverageView view(rig, background, options);
  CoverageMap m;
  m.cell_m = options.cell_m;
  m.heights_m = options.heights_m;
  m.floor = floor;
  m.hazard_left = hazard_left;
  m.occlusion_checked = view.occlusion_checked();
  const FloorFrame frame(floor, hazard_left);
  m.camera_foot_xy = frame.to_floor(cv::Vec3d(0, 0, 0));
  double x_lo = 0, x_hi = 0, y_lo = 0, y_hi = 0;
  for (const Zone& z : zones) {
    if (z.box) {
      x_lo = std::min(x_lo, z.box->x_min_m), x_hi = std::max(x_hi, z.box->x_max_m);
      y_lo = std::min(y_lo, z.box->y_min_m), y_hi = std::max(y_hi, z.box->y_max_m);
    } else {
      x_lo = std::min(x_lo, -z.distance_m), x_hi = std::max(x_hi, z.distance_m);
      y_lo = std::min(y_lo, -z.distance_m), y_hi = std::max(y_hi, z.distance_m);
    }
  }
  const double c = options.cell_m;
  const double col0 = std::floor((x_lo - options.margin_m) / c + 1e-9);
  const double row0 = std::floor((y_lo - options.margin_m) / c + 1e-9);
  if (!(std::abs(col0) < 1e6 && std::abs(row0) < 1e6))
    throw Error("coverage: the zones reach " + fixed(std::max(-x_lo, -y_lo), 1) +
                " m from the hazard, too far for a map of " + fixed(c, 2) + " m cells");
  m.col0 = static_cast<int>(col0);
  m.row0 = static_cast<int>(row0);
  m.x0_m = m.col0 * c;
  m.y0_m = m.row0 * c;
  const double cols = std::ceil((x_hi + options.margin_m - m.x0_m) / c - 1e-9);
  const double rows = std::ceil((y_hi + options.margin_m - m.y0_m) / c - 1e-9);
  if (!(cols * rows <= static_cast<double>(kMaxCells)))
    throw Error("coverage: the zones span " + fixed(cols * c, 1) + " x " + fixed(rows * c, 1) +
                " m, more than " + std::to_string(kMaxCells) + " cells of " + fixed(c, 2) + " m");
  m.cols = std::max(1, static_cast<int>(cols));
  m.rows = std::max(1, static_cast<int>(rows));
  for (size_t h = 0; h < m.heights_m.size(); ++h) {
    cv::Mat v(m.rows, m.cols, CV_8UC1);
    for (int r = 0; r < m.rows; ++r)
      for (int col = 0; col < m.cols; ++col)
        v.at<std::uint8_t>(r, col) =
            static_cast<std::uint8_t>(view.classify(m.point_left(static_cast<int>(h), r, col)));
    m.views.push_back(v);
  }
  m.time_ms = watch.elapsed_ms();
  return m;
}

double ZoneCoverage::uncovered_share(int height) const {
  return cells > 0 ? static_cast<double>(unseen[static_cast<size_t>(height)]) / cells : 0.0;
}

std::vector<ZoneCoverage> zone_coverage(const CoverageMap& map, const std::vector<Zone>& zones) {
  std::vector<ZoneCoverage> out;
  const size_t heights = map.heights_m.size();
  for (const Zone& z : zones) {
    ZoneCoverage zc;
    zc.name = z.name;
    zc.kind = z.kind;
    zc.unseen.assign(heights, 0);
    zc.out_of_view.assign(heights, 0);
    for (int r = 0; r < map.rows; ++r)
      for (int c = 0; c < map.cols; ++c) {
        if (!zone_contains(z, map.cell_center(r, c))) continue;
        ++zc.cells;
        for (size_t h = 0; h < heights; ++h) {
          const CellView v = map.view(static_cast<int>(h), r, c);
          if (v == CellView::kSeen) continue;
          ++zc.unseen[h];
          if (out_of_view(v)) ++zc.out_of_view[h];
        }
      }
    out.push_back(zc);
  }
  return out;
}

BlindPart blind_part(const CoverageMap& map, const Zone& zone, int height) {
  BlindPart b;
  cv::Vec2d bearing_sum(0, 0);
  double min_d = std::numeric_limits<double>::infinity(), max_d = 0;
  for (int r = 0; r < map.rows; ++r)
    for (int c = 0; c < map.cols; ++c) {
      const cv::Vec2d xy = map.cell_center(r, c);
      if (!zone_contains(zone, xy)) continue;
      const CellView v = map.view(height, r, c);
      if (v == CellView::kSeen) continue;
      ++b.cells;
      (out_of_view(v) ? b.out_of_view : b.hidden)++;
      const double d = cv::norm(xy);
      min_d = std::min(min_d, d);
      max_d = std::max(max_d, d);
      b.mean_xy += xy;
      if (d > 1e-9) bearing_sum += xy / d;
    }
  if (b.cells == 0) return b;
  b.min_distance_m = min_d;
  b.max_distance_m = max_d;
  b.mean_xy /= static_cast<double>(b.cells);
  const double resultant = cv::norm(bearing_sum) / b.cells;
  if (resultant < 0.3) {
    b.direction = "all around the hazard";
    return b;
  }
  const cv::Vec2d m = bearing_sum / cv::norm(bearing_sum);
  cv::Vec2d to_camera = map.camera_foot_xy;
  to_camera = cv::norm(to_camera) > 1e-6 ? to_camera / cv::norm(to_camera) : cv::Vec2d(0, -1);
  // The camera looks along -to_camera; its right is that direction turned clockwise (n up).
  const cv::Vec2d camera_right(-to_camera[1], to_camera[0]);
  const double along = m.dot(to_camera);
  constexpr double kCos45 = 0.70710678;
  if (along >= kCos45)
    b.direction = "towards the camera";
  else if (along <= -kCos45)
    b.direction = "away from the camera";
  else
    b.direction = m.dot(camera_right) > 0 ? "to the camera's right" : "to the camera's left";
  return b;
}

std::string describe_blind_part(const ZoneCoverage& zone, const BlindPart& blind, double height_m) {
  std::string s = std::string(to_string(zone.kind)) + " zone '" + zone.name + "': ";
  const double share = zone.cells > 0 ? static_cast<double>(blind.cells) / zone.cells : 0.0;
  if (blind.cells == 0) return s + "all of its floor seen at " + fixed(height_m, 1) + " m";
  s += percent(share, 0) + " of its floor not seen at " + fixed(height_m, 1) + " m";
  const double out = static_cast<double>(blind.out_of_view) / zone.cells;
  const double hidden = static_cast<double>(blind.hidden) / zone.cells;
  if (blind.hidden == 0)
    s += " (out of the cameras' view)";
  else if (blind.out_of_view == 0)
    s += " (hidden behind static objects)";
  else
    s += " (" + percent(out, 0) + " out of the cameras' view, " + percent(hidden, 0) +
         " hidden behind static objects)";
  s += ", within " + fixed(blind.min_distance_m, 1) + "-" + fixed(blind.max_distance_m, 1) +
       " m of the hazard, " + blind.direction;
  return s;
}

CoverageCheck check_coverage(const CoverageMap& map, const std::vector<Zone>& zones,
                             const CoverageCheckOptions& options) {
  options.validate();
  const int h = map.height_index(options.check_height_m);
  if (h < 0)
    throw Error("coverage: the map has no height " + fixed(options.check_height_m, 2) +
                " m (coverage.check_height_m)");
  CoverageCheck check;
  check.zones = zone_coverage(map, zones);
  for (size_t i = 0; i < zones.size(); ++i) {
    if (zones[i].kind != ZoneKind::kStop) continue;
    if (check.zones[i].uncovered_share(h) <= options.max_uncovered_stop_share) continue;
    check.blind.push_back(
        describe_blind_part(check.zones[i], blind_part(map, zones[i], h), map.heights_m[h]));
  }
  return check;
}

std::string coverage_report(const CoverageMap& map, const std::vector<Zone>& zones) {
  std::string s = "coverage map: " + std::to_string(map.cols) + " x " + std::to_string(map.rows) +
                  " floor cells of " + fixed(map.cell_m, 2) + " m around the hazard; ";
  s += map.occlusion_checked
           ? "hidden parts from the learned background\n"
           : "the cameras' view only: occlusion by static objects NOT checked (no background "
             "learned)\n";
  for (const ZoneCoverage& z : zone_coverage(map, zones)) {
    s += "  " + std::string(to_string(z.kind)) + " zone '" + z.name + "' (" +
         std::to_string(z.cells) + " cells): not seen";
    for (size_t h = 0; h < map.heights_m.size(); ++h)
      s += std::string(h ? "," : "") + " " + percent(z.uncovered_share(static_cast<int>(h)), 1) +
           " at " + fixed(map.heights_m[h], 1) + " m";
    s += "\n";
  }
  return s;
}

nlohmann::ordered_json coverage_json(const CoverageMap& map, const std::vector<Zone>& zones) {
  nlohmann::ordered_json j;
  j["cell_m"] = map.cell_m;
  j["x0_m"] = map.x0_m;
  j["y0_m"] = map.y0_m;
  j["col0"] = map.col0;
  j["row0"] = map.row0;
  j["cols"] = map.cols;
  j["rows"] = map.rows;
  j["heights_m"] = map.heights_m;
  j["occlusion_checked"] = map.occlusion_checked;
  j["camera_foot_xy"] = {round_to(map.camera_foot_xy[0], 3), round_to(map.camera_foot_xy[1], 3)};
  nlohmann::ordered_json views = nlohmann::ordered_json::array();
  for (size_t h = 0; h < map.heights_m.size(); ++h) {
    nlohmann::ordered_json rows = nlohmann::ordered_json::array();
    for (int r = 0; r < map.rows; ++r) {
      std::string line(static_cast<size_t>(map.cols), ' ');
      for (int c = 0; c < map.cols; ++c)
        line[static_cast<size_t>(c)] = view_code(map.view(static_cast<int>(h), r, c));
      rows.push_back(line);
    }
    views.push_back(rows);
  }
  j["views"] = views;
  nlohmann::ordered_json zs = nlohmann::ordered_json::array();
  for (const ZoneCoverage& z : zone_coverage(map, zones)) {
    nlohmann::ordered_json shares = nlohmann::ordered_json::array(),
                           out = nlohmann::ordered_json::array();
    for (size_t h = 0; h < map.heights_m.size(); ++h) {
      shares.push_back(round_to(z.uncovered_share(static_cast<int>(h)), 4));
      out.push_back(
          round_to(z.cells > 0 ? static_cast<double>(z.out_of_view[h]) / z.cells : 0.0, 4));
    }
    zs.push_back({{"name", z.name},
                  {"kind", std::string(to_string(z.kind))},
                  {"cells", z.cells},
                  {"uncovered_share", shares},
                  {"out_of_view_share", out}});
  }
  j["zones"] = zs;
  return j;
}

namespace {

const cv::Scalar kSeenColour(150, 220, 150);
const cv::Scalar kOutColour(90, 90, 90);
const cv::Scalar kHiddenColour(120, 120, 235);
const cv::Scalar kUnknownColour(210, 130, 200);
const cv::Scalar kWhite(255, 255, 255);
const cv::Scalar kBlack(0, 0, 0);

cv::Scalar cell_colour(CellView v) {
  switch (v) {
    case CellView::kSeen:
      return kSeenColour;
    case CellView::kOutOfView:
    case CellView::kTooNear:
      return kOutColour;
    case CellView::kHiddenLeft:
    case CellView::kHiddenRight:
      return kHiddenColour;
    case CellView::kUnknown:
      return kUnknownColour;
  }
  return kBlack;
}

cv::Scalar zone_colour(ZoneKind k) {
  switch (k) {
    case ZoneKind::kWarning:
      return {0, 200, 255};
    case ZoneKind::kSlow:
      return {0, 130, 255};
    case ZoneKind::kStop:
      return {0, 0, 210};
  }
  return kBlack;
}

void text(cv::Mat& img, const std::string& s, cv::Point at, double scale = 0.4) {
  cv::putText(img, s, at, cv::FONT_HERSHEY_SIMPLEX, scale, kBlack, 1, cv::LINE_AA);
}

}  // namespace

cv::Mat draw_coverage_map(const CoverageMap& map, const std::vector<Zone>& zones, int ppc) {
  require_option(ppc >= 1 && ppc <= 32, "px_per_cell", std::to_string(ppc), "1..32");
  constexpr int kTitle = 20, kGap = 10, kLegend = 48, kMinWidth = 560;
  const int pw = map.cols * ppc, ph = map.rows * ppc;
  const int n = static_cast<int>(map.heights_m.size());
  const int width = std::max(kMinWidth, n * pw + (n + 1) * kGap);
  cv::Mat img(kTitle + ph + kGap + kLegend, width, CV_8UC3, kWhite);
  const std::vector<ZoneCoverage> zc = zone_coverage(map, zones);
  const double px_per_m = ppc / map.cell_m;
  for (int h = 0; h < n; ++h) {
    const int left = kGap + h * (pw + kGap), top = kTitle;
    // Floor point (x, y) to the panel's pixel: y grows upwards (away from the camera).
    const auto to_px = [&](const cv::Vec2d& xy) {
      return cv::Point(left + static_cast<int>(std::lround((xy[0] - map.x0_m) * px_per_m)),
                       top + ph - static_cast<int>(std::lround((xy[1] - map.y0_m) * px_per_m)));
    };
    for (int r = 0; r < map.rows; ++r)
      for (int c = 0; c < map.cols; ++c) {
        const cv::Rect cell(left + c * ppc, top + (map.rows - 1 - r) * ppc, ppc, ppc);
        cv::rectangle(img, cell, cell_colour(map.view(h, r, c)), cv::FILLED);
      }
    for (const Zone& z : zones) {
      if (z.box)
        cv::rectangle(img, to_px({z.box->x_min_m, z.box->y_min_m}),
                      to_px({z.box->x_max_m, z.box->y_max_m}), zone_colour(z.kind), 2, cv::LINE_AA);
      else
        cv::circle(img, to_px({0, 0}), static_cast<int>(std::lround(z.distance_m * px_per_m)),
                   zone_colour(z.kind), 2, cv::LINE_AA);
    }
    const cv::Point hz = to_px({0, 0});
    cv::drawMarker(img, hz, kBlack, cv::MARKER_CROSS, std::max(8, 3 * ppc), 2);
    // The bearing of the camera's foot: an arrow from the hazard, halfway to the panel's edge.
    cv::Vec2d dir = map.camera_foot_xy;
    if (cv::norm(dir) > 1e-6) {
      dir /= cv::norm(dir);
      const double reach = 0.45 * std::min(pw, ph) / px_per_m;
      const cv::Point tip = to_px(dir * reach);
      cv::arrowedLine(img, hz, tip, kBlack, 1, cv::LINE_AA, 0, 0.15);
      text(img, "camera", tip + cv::Point(3, -3), 0.35);
    }
    // 1 m scale bar in the panel's upper left corner.
    const int bar = static_cast<int>(std::lround(px_per_m));
    cv::line(img, {left + 4, top + 8}, {left + 4 + bar, top + 8}, kWhite, 3);
    cv::line(img, {left + 4, top + 8}, {left + 4 + bar, top + 8}, kBlack, 1);
    text(img, "1 m", {left + 6 + bar, top + 12}, 0.35);
    std::string title = fixed(map.heights_m[static_cast<size_t>(h)], 1) + " m";
    for (const ZoneCoverage& z : zc)
      if (z.kind == ZoneKind::kStop)
        title += ", " + z.name + " " + percent(z.uncovered_share(h), 0);
    title += " unseen";
    text(img, title, {left, kTitle - 6});
  }
  // Legend: the cell colours, then the zones, the hazard and the camera.
  int x = kGap;
  const int y1 = kTitle + ph + kGap + 12, y2 = y1 + 20;
  const auto swatch = [&](const cv::Scalar& colour, const std::string& label, int y) {
    cv::rectangle(img, cv::Rect(x, y - 9, 12, 12), colour, cv::FILLED);
    text(img, label, {x + 16, y + 1});
    int base = 0;
    x += 16 + cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, 0.4, 1, &base).width + 14;
  };
  swatch(kSeenColour, "seen by both cameras", y1);
  swatch(kOutColour, "out of view", y1);
  swatch(kHiddenColour, "hidden by static objects", y1);
  swatch(kUnknownColour, map.occlusion_checked ? "no background depth" : "(occlusion not checked)",
         y1);
  x = kGap;
  for (ZoneKind k : {ZoneKind::kWarning, ZoneKind::kSlow, ZoneKind::kStop}) {
    cv::line(img, {x, y2 - 3}, {x + 12, y2 - 3}, zone_colour(k), 2);
    const std::string label = std::string(to_string(k)) + " zone";
    text(img, label, {x + 16, y2 + 1});
    int base = 0;
    x += 16 + cv::getTextSize(label, cv::FONT_HERSHEY_SIMPLEX, 0.4, 1, &base).width + 14;
  }
  cv::drawMarker(img, {x + 6, y2 - 3}, kBlack, cv::MARKER_CROSS, 10, 2);
  text(img, "hazard; arrow: towards the camera; panels: body-part height", {x + 16, y2 + 1});
  return img;
}

}  // namespace headloc
