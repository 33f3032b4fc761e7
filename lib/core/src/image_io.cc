#include "headloc/core/image_io.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {

cv::Mat load_image(const std::filesystem::path& path, ImageMode mode) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw FileError(path, "no such image file");
  if (std::filesystem::is_directory(path, ec)) throw FileError(path, "is a folder, not an image");
  int flags = cv::IMREAD_UNCHANGED;
  if (mode == ImageMode::kColor) flags = cv::IMREAD_COLOR;
  if (mode == ImageMode::kGray) flags = cv::IMREAD_GRAYSCALE;
  cv::Mat image;
  try {
    image = cv::imread(path.string(), flags);
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("cannot decode image: ") + e.what());
  }
  if (image.empty())
    throw FileError(path, "cannot decode image (empty, truncated or not an image)");
  if (mode == ImageMode::kAsIs && image.channels() == 4)
    cv::cvtColor(image, image, cv::COLOR_BGRA2BGR);
  return image;
}

void save_image(const std::filesystem::path& path, const cv::Mat& image) {
  if (image.empty()) throw FileError(path, "refusing to write an empty image");
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    bool ok = false;
    try {
      ok = cv::imwrite(tmp.string(), image);
    } catch (const cv::Exception& e) {
      throw FileError(path, std::string("cannot write image: ") + e.what());
    }
    if (!ok) throw FileError(path, "cannot write image (unknown extension or unwritable folder)");
  });
}

std::string describe(const cv::Mat& image) {
  std::string kind;
  switch (image.type()) {
    case CV_8UC1:
      kind = "grey";
      break;
    case CV_8UC3:
      kind = "BGR";
      break;
    case CV_8UC4:
      kind = "BGRA";
      break;
    case CV_16UC1:
      kind = "16-bit grey";
      break;
    case CV_32FC1:
      kind = "float";
      break;
    default:
      kind = "type " + std::to_string(image.type());
      break;
  }
  return std::to_string(image.cols) + "x" + std::to_string(image.rows) + " " + kind;
}

void require_same_shape(const cv::Mat& left, const cv::Mat& right, const std::string& what) {
  if (left.empty() || right.empty())
    throw Error(what + ": " + (left.empty() ? "left" : "right") + " image is empty");
  if (left.size() != right.size() || left.type() != right.type())
    throw Error(what + ": left is " + describe(left) + ", right is " + describe(right) +
                " (they must match)");
}

cv::Mat to_gray(const cv::Mat& image) {
  if (image.channels() == 1) return image;
  cv::Mat gray;
  cv::cvtColor(image, gray, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return gray;
}

}  // namespace headloc
