// Image loading and saving with errors that name the file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <span>
#include <string>

#include <opencv2/core.hpp>

namespace headloc {

enum class ImageMode {
  kAsIs,   // as stored (grey stays grey, colour is BGR; alpha dropped; 16-bit kept)
  kColor,  // 8-bit BGR
  kGray,   // 8-bit grey
};

// An image decoded from memory, or why it could not be.
struct DecodedImage {
  cv::Mat image;      // empty when error is set
  std::string error;  // why the bytes are not one complete, intact image; empty when decoded
};

// Decodes an encoded image held in memory (JPEG, PNG or any format OpenCV reads). Never throws.
//
// A JPEG is first read in full by libjpeg with an error manager that turns every warning into a
// failure: libjpeg (and so cv::imdecode) decodes a JPEG cut short, or with corrupt entropy-coded
// data, "successfully" with a warning and fills what is missing with flat grey, which for a safety
// monitor is a frame in which a person can vanish. Premature end, corrupt data ("bad Huffman
// code", "premature end of data segment"), extraneous bytes before a marker: each is an error
// that names libjpeg's message ("JPEG: Premature end of JPEG file"). Bytes after the end-of-image
// marker (padding in some cameras' MJPEG buffers) do not matter. Then OpenCV decodes the pixels
// as before (EXIF orientation and CMYK included). PNG relies on libpng, which fails on a short
// file and on a chunk whose CRC does not match.
DecodedImage decode_image(std::span<const std::uint8_t> bytes, ImageMode mode = ImageMode::kAsIs);

// Why the JPEG in bytes is damaged (libjpeg's first warning or error, as above), or an empty
// string if libjpeg reads all of it cleanly. Every coefficient is entropy-decoded (that is where
// damage shows), the pixels only at 1/8 scale in grey: 0.8 ms for a 640x480 frame here, against
// 1.3 ms for OpenCV's full decode.
std::string jpeg_damage(std::span<const std::uint8_t> bytes);

// Loads an image. Throws FileError if the file is missing, unreadable, empty, not an image, or
// damaged (decode_image: a truncated or corrupt JPEG is an error, not a half-grey image).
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
