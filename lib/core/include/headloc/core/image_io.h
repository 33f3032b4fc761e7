// Image loading and saving with errors that name the file.
#pragma once

#include <filesystem>
#include <string>

#include <opencv2/core.hpp>

namespace headloc {

enum class ImageMode {
  kAsIs,   // as stored (grey stays grey, colour is BGR; alpha dropped; 16-bit kept)
  kColor,  // 8-bit BGR
  kGray,   // 8-bit grey
};

// Loads an image. Throws FileError if the file is missing, unreadable, empty or not an image.
cv::Mat load_image(const std::filesystem::path& path, ImageMode mode = ImageMode::kAsIs);

// Writes an image (format by extension), atomically. Throws FileError on failure.
void save_image(const std::filesystem::path& path, const cv::Mat& image);

// "640x480 BGR" style description, for messages.
std::string describe(const cv::Mat& image);

// Throws Error unless left and right have the same size and type ("left is 640x480 BGR, right is
// 640x480 grey"). what names the pair in the message.
void require_same_shape(const cv::Mat& left, const cv::Mat& right, const std::string& what);

// Converts BGR (or BGRA) to grey; grey passes through (no copy).
cv::Mat to_gray(const cv::Mat& image);

}  // namespace headloc
