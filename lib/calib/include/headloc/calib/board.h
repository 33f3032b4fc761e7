// Calibration boards and their detection in images.
//
// A chessboard of COLS x ROWS inner corners with square side s (metres). Board frame: origin at the
// first inner corner, x along a row (COLS corners), y down the columns, z into the board; corner
// (i, j) (column i, row j) is at (i s, j s, 0), listed row by row as OpenCV lists detected corners.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

struct BoardSpec {
  int cols = 9;             // inner corners along a row, >= 2
  int rows = 6;             // inner corners along a column, >= 2
  double square_m = 0.025;  // side of a square, metres, > 0

  int corner_count() const { return cols * rows; }
  cv::Size pattern_size() const { return {cols, rows}; }
  // Throws OptionError naming the field and the value.
  void validate() const;
};

// Parses "COLSxROWS" ("9x6"). Throws OptionError("board = 9-6: expected COLSxROWS ...").
BoardSpec parse_board(const std::string& text, double square_m);

// Reads a board definition (OpenCV FileStorage YAML, as in calib/boards/):
//   type: chessboard
//   cols: 9          # inner corners along a row
//   rows: 6          # inner corners along a column
//   square_m: 0.025  # square side, metres
// Throws FileError naming the file and the key.
BoardSpec read_board(const std::filesystem::path& path);

// The board's corners in the board frame (z = 0), row by row, metres.
std::vector<cv::Point3f> board_object_points(const BoardSpec& board);

// The board as a printable picture (8-bit BGR): (cols + 1) x (rows + 1) squares of square_px,
// the first one black, inside a white margin of margin_squares squares. Printed so that a
// square measures square_m, the picture's side is (cols + 1 + 2 margin_squares) square_m.
cv::Mat draw_chessboard_picture(const BoardSpec& board, int square_px, int margin_squares = 1);

struct DetectionOptions {
  // Sub-pixel search half-window as a fraction of the smallest spacing between neighbouring
  // corners in the image (0, 0.5]: the window must stay inside one square or it sees the
  // neighbouring corners (a fixed 11x11 window ruins small boards).
  double window_fraction = 0.3;
  int min_half_window_px = 2;  // clamp of the half-window, pixels, >= 1
  int max_half_window_px = 8;  // pixels, >= min_half_window_px
  int max_iterations = 100;    // cornerSubPix iterations, >= 1
  double epsilon_px = 1e-3;    // cornerSubPix convergence, pixels, > 0
  void validate() const;
};

struct BoardDetection {
  std::vector<cv::Point2f> corners;  // refined, row by row like board_object_points, pixels
  int half_window_px = 0;            // the sub-pixel half-window used (window 2w+1 square)
  double min_spacing_px = 0.0;       // smallest neighbour spacing of the detected grid, pixels
};

// Smallest distance between neighbouring corners of a COLS x ROWS grid of points, pixels.
double min_corner_spacing(const std::vector<cv::Point2f>& corners, cv::Size pattern);

// The sub-pixel half-window for a grid of this spacing: round(fraction * spacing), clamped.
int adaptive_half_window(double min_spacing_px, const DetectionOptions& options);

// Finds the board in an 8-bit grey or BGR image and refines the corners. An image without the
// whole board is an expected outcome: std::nullopt.
std::optional<BoardDetection> detect_board(const cv::Mat& image, const BoardSpec& board,
                                           const DetectionOptions& options = {});

}  // namespace headloc
