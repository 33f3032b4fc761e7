#include "headloc/calib/floor_board.h"

#include <algorithm>
#include <cmath>

#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"

namespace headloc {

namespace fs = std::filesystem;

void BoardFloorOptions::validate() const {
  require_option(board_thickness_m >= 0 && board_thickness_m <= 0.1, "board_thickness_m",
                 fixed(board_thickness_m, 4), "0..0.1 metres");
  require_option(max_row_error_px > 0, "max_row_error_px", fixed(max_row_error_px, 3), "> 0");
  require_option(max_scale_error > 0 && max_scale_error < 1, "max_scale_error",
                 fixed(max_scale_error, 3), "(0, 1)");
  require_option(max_plane_rms_m > 0, "max_plane_rms_m", fixed(max_plane_rms_m, 4), "> 0");
  require_option(max_tilt_deg > 0 && max_tilt_deg <= 90, "max_tilt_deg", fixed(max_tilt_deg, 2),
                 "(0, 90] degrees");
  detection.validate();
}

void LiveFloorOptions::validate() const {
  require_option(skip_frames >= 0, "skip_frames", std::to_string(skip_frames), ">= 0");
  require_option(max_frames >= 1, "max_frames", std::to_string(max_frames), ">= 1");
  require_option(agreeing >= 1 && agreeing <= max_frames, "agreeing", std::to_string(agreeing),
                 "1..max_frames");
  require_option(agree_deg > 0 && agree_deg <= 10, "agree_deg", fixed(agree_deg, 3),
                 "(0, 10] degrees");
  require_option(agree_m > 0 && agree_m <= 0.5, "agree_m", fixed(agree_m, 4), "(0, 0.5] metres");
}

void rectify_pair(const Rig& rig, const cv::Mat& left_raw, const cv::Mat& right_raw,
                  cv::Mat& left_rect, cv::Mat& right_rect) {
  require_image_size(rig, left_raw.size(), "the left image");
  require_image_size(rig, right_raw.size(), "the right image");
  const auto rectify = [&](const cv::Mat& raw, const cv::Matx33d& K, const cv::Mat& D,
                           const cv::Matx33d& R, const cv::Matx34d& P, cv::Mat& out) {
    cv::Mat map_x, map_y;
    const cv::Matx33d p3(P(0, 0), P(0, 1), P(0, 2), P(1, 0), P(1, 1), P(1, 2), P(2, 0), P(2, 1),
                         P(2, 2));
    cv::initUndistortRectifyMap(K, D, R, p3, rig.image_size, CV_32FC1, map_x, map_y);
    cv::Mat bgr;
    if (raw.channels() == 1)
      cv::cvtColor(raw, bgr, cv::COLOR_GRAY2BGR);
    else
      bgr = raw;
    cv::remap(bgr, out, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
  };
  rectify(left_raw, rig.K1, rig.D1, rig.R1, rig.P1, left_rect);
  rectify(right_raw, rig.K2, rig.D2, rig.R2, rig.P2, right_rect);
}

namespace {

double row_error_rms(const std::vector<cv::Point2f>& l, const std::vector<cv::Point2f>& r) {
  double sum2 = 0;
  for (size_t i = 0; i < l.size(); ++i) sum2 += std::pow(l[i].y - r[i].y, 2);
  return std::sqrt(sum2 / static_cast<double>(std::max<size_t>(1, l.size())));
}

double mean_neighbour_distance(const std::vector<cv::Vec3d>& p, const BoardSpec& board) {
  const auto at = [&](int i, int j) -> const cv::Vec3d& {
    return p[static_cast<size_t>(j) * static_cast<size_t>(board.cols) + static_cast<size_t>(i)];
  };
  double sum = 0;
  int n = 0;
  for (int j = 0; j < board.rows; ++j) {
    for (int i = 0; i < board.cols; ++i) {
      if (i + 1 < board.cols) {
        sum += cv::norm(at(i, j) - at(i + 1, j));
        ++n;
      }
      if (j + 1 < board.rows) {
        sum += cv::norm(at(i, j) - at(i, j + 1));
        ++n;
      }
    }
  }
  return n > 0 ? sum / n : 0.0;
}

}  // namespace

BoardFloor measure_floor_from_board(const Rig& rig, const cv::Mat& left_raw,
                                    const cv::Mat& right_raw, const BoardSpec& board,
                                    const BoardFloorOptions& options) {
  board.validate();
  options.validate();
  BoardFloor r;
  rectify_pair(rig, left_raw, right_raw, r.left_rectified, r.right_rectified);
  const auto left = detect_board(r.left_rectified, board, options.detection);
  const auto right = detect_board(r.right_rectified, board, options.detection);
  r.found_left = left.has_value();
  r.found_right = right.has_value();
  if (!left || !right) {
    r.refused = std::string("the ") + std::to_string(board.cols) + "x" +
                std::to_string(board.rows) + " board was not found in the " +
                (!left && !right ? "left and right views"
                 : !left         ? "left view"
                                 : "right view") +
                " (it must lie wholly inside both images, evenly lit, without glare)";
    return r;
  }
  r.corners_left = left->corners;
  r.corners_right = right->corners;
  // OpenCV may list a board's corners from either end: take the right view's order that puts
  // each corner on its left partner's row.
  std::vector<cv::Point2f> reversed(r.corners_right.rbegin(), r.corners_right.rend());
  if (row_error_rms(r.corners_left, reversed) < row_error_rms(r.corners_left, r.corners_right))
    r.corners_right = reversed;
  r.row_error_rms_px = row_error_rms(r.corners_left, r.corners_right);
  for (size_t i = 0; i < r.corners_left.size(); ++i)
    r.corners_3d.push_back(triangulate_rectified(rig, r.corners_left[i], r.corners_right[i]));
  for (const cv::Vec3d& p : r.corners_3d) {
    if (!std::isfinite(p[2])) {
      r.refused = "a board corner has no positive disparity (left and right views swapped?)";
      return r;
    }
  }
  if (r.row_error_rms_px > options.max_row_error_px) {
    r.refused = "the board's corners are " + fixed(r.row_error_rms_px, 2) +
                " px RMS apart in height between the rectified views (at most " +
                fixed(options.max_row_error_px, 2) +
                "): the rig does not match these cameras; recalibrate or give the right rig";
    return r;
  }
  r.square_measured_m = mean_neighbour_distance(r.corners_3d, board);
  const double scale = r.square_measured_m / board.square_m;
  if (std::abs(scale - 1) > options.max_scale_error) {
    r.refused = "the board's squares measure " + fixed(r.square_measured_m * 1000, 1) +
                " mm in 3D, the board says " + fixed(board.square_m * 1000, 1) +
                " mm: a wrong --square or board, or a rig whose baseline is off";
    return r;
  }
  r.board_fit = fit_plane(r.corners_3d);
  cv::Vec3d centre(0, 0, 0);
  for (const cv::Vec3d& p : r.corners_3d) centre += p;
  centre *= 1.0 / static_cast<double>(r.corners_3d.size());
  r.board_distance_m = cv::norm(centre);
  if (r.board_fit.rms_m > options.max_plane_rms_m) {
    r.refused = "the board's corners lie " + fixed(r.board_fit.rms_m * 1000, 1) +
                " mm RMS off one plane (at most " + fixed(options.max_plane_rms_m * 1000, 1) +
                "): the board is bent or does not lie flat";
    return r;
  }
  r.floor_plane = offset_plane(r.board_fit.plane, -options.board_thickness_m);
  r.camera_height_m = r.floor_plane[3];
  r.tilt_deg = plane_tilt_deg(r.floor_plane);
  if (r.tilt_deg > options.max_tilt_deg) {
    r.refused = "the board's plane is " + fixed(r.tilt_deg, 1) +
                " degrees from the camera's down direction (at most " +
                fixed(options.max_tilt_deg, 1) + "): it is not lying on the floor";
    return r;
  }
  if (!(r.camera_height_m > 0)) {
    r.refused = "the floor under the board is not below the camera";
    return r;
  }
  r.ok = true;
  return r;
}

cv::Mat board_floor_picture(const Rig& rig, const BoardFloor& result) {
  cv::Mat picture = result.left_rectified.clone();
  if (picture.empty()) return picture;
  if (result.ok) draw_floor_grid(picture, rig, result.floor_plane, 0.5, 8.0);
  for (const cv::Point2f& c : result.corners_left)
    cv::circle(picture, c, 3, cv::Scalar(0, 0, 255), 1, cv::LINE_AA);
  const std::string text = result.ok
                               ? "floor: height " + fixed(result.camera_height_m, 3) +
                                     " m, pitch " + fixed(result.tilt_deg, 2) + " deg (0.5 m grid)"
                               : "refused: " + result.refused.substr(0, 60);
  cv::putText(picture, text, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 3,
              cv::LINE_AA);
  cv::putText(picture, text, {8, 20}, cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(255, 255, 255), 1,
              cv::LINE_AA);
  return picture;
}

std::string board_floor_report_json(const BoardFloor& r, const BoardSpec& board,
                                    const BoardFloorOptions& options) {
  nlohmann::ordered_json j;
  j["ok"] = r.ok;
  j["refused"] = r.refused;
  if (r.ok) {
    j["floor_plane"] = {r.floor_plane[0], r.floor_plane[1], r.floor_plane[2], r.floor_plane[3]};
    j["camera_height_m"] = r.camera_height_m;
    j["tilt_deg"] = r.tilt_deg;
  }
  j["board"] = {{"cols", board.cols},
                {"rows", board.rows},
                {"square_m", board.square_m},
                {"thickness_m", options.board_thickness_m}};
  j["found_left"] = r.found_left;
  j["found_right"] = r.found_right;
  j["corners"] = r.corners_3d.size();
  j["row_error_rms_px"] = r.row_error_rms_px;
  j["square_measured_m"] = r.square_measured_m;
  j["board_plane_rms_m"] = r.board_fit.rms_m;
  j["board_plane_max_m"] = r.board_fit.max_m;
  j["board_distance_m"] = r.board_distance_m;
  return j.dump(2) + "\n";
}

LiveBoardFloor measure_floor_live(const Rig& rig, const PairGrabber& grab, const BoardSpec& board,
                                  const BoardFloorOptions& options, const LiveFloorOptions& live,
                                  const std::function<void(const std::string&)>& progress) {
  live.validate();
  require_option(static_cast<bool>(grab), "grab", "none", "a pair grabber");
  const auto grab_pair = [&](cv::Mat& left, cv::Mat& right) {
    if (!grab(left, right) || left.empty() || right.empty())
      throw Error("live floor: the cameras stopped delivering pairs");
  };
  cv::Mat left, right;
  for (int i = 0; i < live.skip_frames; ++i) grab_pair(left, right);
  LiveBoardFloor out;
  std::vector<BoardFloor> run;  // the consecutive successful measurements so far
  for (out.frames = 1; out.frames <= live.max_frames; ++out.frames) {
    grab_pair(left, right);
    BoardFloor r = measure_floor_from_board(rig, left, right, board, options);
    if (!r.ok) {
      run.clear();
    } else {
      // The new measurement must agree with every one of the run; else it starts a new run.
      const bool agrees = std::all_of(run.begin(), run.end(), [&](const BoardFloor& o) {
        return plane_angle_deg(o.floor_plane, r.floor_plane) <= live.agree_deg &&
               std::abs(o.camera_height_m - r.camera_height_m) <= live.agree_m;
      });
      if (!agrees) run.clear();
      run.push_back(r);
    }
    if (progress && (out.frames % 30 == 0 || static_cast<int>(run.size()) == live.agreeing))
      progress("live floor: pair " + std::to_string(out.frames) + ": " +
               (r.ok ? "board measured (" + std::to_string(run.size()) + " of " +
                           std::to_string(live.agreeing) + " agreeing)"
                     : "refused: " + r.refused));
    out.floor = std::move(r);
    out.left_raw = left.clone();
    out.right_raw = right.clone();
    if (static_cast<int>(run.size()) >= live.agreeing) return out;
  }
  out.frames = live.max_frames;
  out.floor.ok = false;
  out.floor.refused =
      "no " + std::to_string(live.agreeing) + " consecutive pairs measured the same floor in " +
      std::to_string(live.max_frames) + " pairs; the last: " +
      (out.floor.refused.empty() ? "measured, but moved from the one before" : out.floor.refused);
  return out;
}

BoardFloor run_floor_from_board(const FloorFromBoardRun& run) {
  require_option(!run.rig.empty(), "rig", "''", "the calibrated rig file (--rig)");
  const bool live = static_cast<bool>(run.grab);
  require_option(live || (!run.left.empty() && !run.right.empty()), "floor-left / floor-right",
                 "''", "the left and right image of the board lying on the floor");
  const Rig rig = read_rig(run.rig);
  BoardFloor r;
  if (live) {
    LiveBoardFloor l =
        measure_floor_live(rig, run.grab, run.board, run.options, run.live, run.progress);
    if (!run.save_dir.empty() && !l.left_raw.empty()) {
      save_image(run.save_dir / "floor_left.png", l.left_raw);
      save_image(run.save_dir / "floor_right.png", l.right_raw);
    }
    r = std::move(l.floor);
  } else {
    const cv::Mat left = load_image(run.left, ImageMode::kColor);
    const cv::Mat right = load_image(run.right, ImageMode::kColor);
    r = measure_floor_from_board(rig, left, right, run.board, run.options);
  }
  // The report and the picture are written refused or not: they show the user why.
  if (!run.report.empty())
    write_text_atomic(run.report, board_floor_report_json(r, run.board, run.options));
  if (!run.picture.empty() && !r.left_rectified.empty())
    save_image(run.picture, board_floor_picture(rig, r));
  if (!r.ok)
    throw Error("floor from " + (live ? std::string("the live cameras") : run.left.string()) +
                ": refused: " + r.refused);
  if (run.out.empty() || fs::absolute(run.out) == fs::absolute(run.rig)) {
    write_rig_floor(run.rig, r.floor_plane, true);
  } else {
    Rig with_floor = rig;
    with_floor.floor_plane = r.floor_plane;
    with_floor.camera_height = r.camera_height_m;
    write_rig(with_floor, run.out);
  }
  return r;
}

}  // namespace headloc
