#include "headloc/calib/board.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <regex>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc {

void BoardSpec::validate() const {
  require_option(cols >= 2, "board.cols", std::to_string(cols), "at least 2 inner corners");
  require_option(rows >= 2, "board.rows", std::to_string(rows), "at least 2 inner corners");
  require_option(std::isfinite(square_m) && square_m > 0, "board.square_m",
                 std::to_string(square_m), "a square side > 0 metres");
}

BoardSpec parse_board(const std::string& text, double square_m) {
  static const std::regex kPattern(R"(^\s*(\d+)\s*[xX]\s*(\d+)\s*$)");
  std::smatch m;
  if (!std::regex_match(text, m, kPattern))
    throw OptionError("board = " + text +
                      ": expected COLSxROWS inner corners of a chessboard, e.g. 9x6");
  BoardSpec board;
  try {
    board.cols = std::stoi(m[1].str());
    board.rows = std::stoi(m[2].str());
  } catch (const std::exception&) {
    throw OptionError("board = " + text + ": the corner counts are too large");
  }
  board.square_m = square_m;
  board.validate();
  return board;
}

BoardSpec read_board(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) throw FileError(path, "no such board file");
  cv::FileStorage fs;
  try {
    if (!fs.open(path.string(), cv::FileStorage::READ | cv::FileStorage::FORMAT_AUTO))
      throw FileError(path, "cannot be opened as an OpenCV FileStorage (YAML/XML) board file");
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("not a valid OpenCV FileStorage file: ") + e.what());
  }
  const cv::FileNode type = fs["type"];
  if (!type.empty() && (!type.isString() || type.string() != "chessboard"))
    throw FileError(path, "key 'type' must be 'chessboard' (the only board headloc detects)");
  auto number = [&](const char* key) {
    const cv::FileNode n = fs[key];
    if (n.empty()) throw FileError(path, std::string("missing key '") + key + "'");
    if (!n.isInt() && !n.isReal())
      throw FileError(path, std::string("key '") + key + "' must be a number");
    return static_cast<double>(n);
  };
  BoardSpec b;
  const double cols = number("cols"), rows = number("rows");
  if (cols != std::floor(cols) || rows != std::floor(rows) || cols > 1000 || rows > 1000)
    throw FileError(path, "keys 'cols' and 'rows' must be whole corner counts");
  b.cols = static_cast<int>(cols);
  b.rows = static_cast<int>(rows);
  b.square_m = number("square_m");
  try {
    b.validate();
  } catch (const Error& e) {
    throw FileError(path, e.what());
  }
  return b;
}

std::vector<cv::Point3f> board_object_points(const BoardSpec& board) {
  std::vector<cv::Point3f> points;
  points.reserve(static_cast<size_t>(board.corner_count()));
  for (int j = 0; j < board.rows; ++j)
    for (int i = 0; i < board.cols; ++i)
      points.emplace_back(static_cast<float>(i * board.square_m),
                          static_cast<float>(j * board.square_m), 0.0f);
  return points;
}

void DetectionOptions::validate() const {
  require_option(window_fraction > 0 && window_fraction <= 0.5, "detection.window_fraction",
                 std::to_string(window_fraction), "in (0, 0.5]");
  require_option(min_half_window_px >= 1, "detection.min_half_window_px",
                 std::to_string(min_half_window_px), ">= 1 pixel");
  require_option(max_half_window_px >= min_half_window_px, "detection.max_half_window_px",
                 std::to_string(max_half_window_px), ">= min_half_window_px");
  require_option(max_iterations >= 1, "detection.max_iterations", std::to_string(max_iterations),
                 ">= 1");
  require_option(epsilon_px > 0, "detection.epsilon_px", std::to_string(epsilon_px), "> 0");
}

double min_corner_spacing(const std::vector<cv::Point2f>& corners, cv::Size pattern) {
  assert(corners.size() == static_cast<size_t>(pattern.area()));
  double best = std::numeric_limits<double>::infinity();
  for (int j = 0; j < pattern.height; ++j)
    for (int i = 0; i < pattern.width; ++i) {
      const cv::Point2f& p = corners[static_cast<size_t>(j * pattern.width + i)];
      if (i + 1 < pattern.width)
        best =
            std::min(best, cv::norm(p - corners[static_cast<size_t>(j * pattern.width + i + 1)]));
      if (j + 1 < pattern.height)
        best =
            std::min(best, cv::norm(p - corners[static_cast<size_t>((j + 1) * pattern.width + i)]));
    }
  return best;
}

int adaptive_half_window(double min_spacing_px, const DetectionOptions& options) {
  const int w = static_cast<int>(std::lround(options.window_fraction * min_spacing_px));
  return std::clamp(w, options.min_half_window_px, options.max_half_window_px);
}

std::optional<BoardDetection> detect_board(const cv::Mat& image, const BoardSpec& board,
                                           const DetectionOptions& options) {
  const cv::Mat gray = to_gray(image);
  std::vector<cv::Point2f> corners;
  const int flags = cv::CALIB_CB_ADAPTIVE_THRESH | cv::CALIB_CB_NORMALIZE_IMAGE;
  if (!cv::findChessboardCorners(gray, board.pattern_size(), corners, flags)) return std::nullopt;
  if (corners.size() != static_cast<size_t>(board.corner_count())) return std::nullopt;
  BoardDetection detection;
  detection.min_spacing_px = min_corner_spacing(corners, board.pattern_size());
  detection.half_window_px = adaptive_half_window(detection.min_spacing_px, options);
  const int w = detection.half_window_px;
  cv::cornerSubPix(gray, corners, cv::Size(w, w), cv::Size(-1, -1),
                   cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS,
                                    options.max_iterations, options.epsilon_px));
  detection.corners = std::move(corners);
  return detection;
}

cv::Mat draw_chessboard_picture(const BoardSpec& board, int square_px, int margin_squares) {
  board.validate();
  require_option(square_px >= 4, "square_px", std::to_string(square_px), ">= 4 pixels");
  require_option(margin_squares >= 0, "margin_squares", std::to_string(margin_squares), ">= 0");
  const int w = (board.cols + 1 + 2 * margin_squares) * square_px;
  const int h = (board.rows + 1 + 2 * margin_squares) * square_px;
  cv::Mat picture(h, w, CV_8UC3, cv::Scalar(255, 255, 255));
  for (int j = 0; j <= board.rows; ++j) {
    for (int i = 0; i <= board.cols; ++i) {
      if ((i + j) % 2 != 0) continue;
      const cv::Rect square((i + margin_squares) * square_px, (j + margin_squares) * square_px,
                            square_px, square_px);
      picture(square).setTo(cv::Scalar(0, 0, 0));
    }
  }
  return picture;
}

}  // namespace headloc
