#include "headloc/core/image_io.h"

// jpeglib.h needs FILE and size_t declared first.
#include <stdio.h>

#include <csetjmp>
#include <cstddef>
#include <fstream>
#include <iterator>
#include <limits>
#include <vector>

#include <jpeglib.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {

namespace {

// libjpeg's error manager, made strict: an error and every warning end the read with the message
// (libjpeg's default prints warnings and decodes on, filling what is missing with grey).
// longjmp leaves read_jpeg_strictly(), which holds no C++ object with a destructor.
struct StrictJpegErrors {
  jpeg_error_mgr mgr;
  std::jmp_buf jump;
  char message[JMSG_LENGTH_MAX];
};

[[noreturn]] void fail_jpeg(j_common_ptr cinfo) {
  auto* e = reinterpret_cast<StrictJpegErrors*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, e->message);
  std::longjmp(e->jump, 1);
}

void on_jpeg_message(j_common_ptr cinfo, int level) {
  if (level < 0) fail_jpeg(cinfo);  // a warning: the data is damaged; trace messages are ignored
}

// The largest image read, in pixels: OpenCV's own default limit (CV_IO_MAX_IMAGE_PIXELS), so
// that a forged header cannot make the coefficient pass allocate more than the decode would.
constexpr double kMaxPixels = static_cast<double>(1 << 30);

// Reads the whole JPEG (headers, every scan's entropy-coded data, up to the end-of-image marker).
// Returns false with errors->message set on the first error or warning. The pixels are made at
// 1/8 scale in grey (every coefficient is still entropy-decoded, which is where damage shows):
// a fraction of a full decode, and no image-sized buffer.
bool read_jpeg_strictly(jpeg_decompress_struct* cinfo, StrictJpegErrors* errors,
                        const std::uint8_t* data, std::size_t size, std::vector<JSAMPLE>& row) {
  if (setjmp(errors->jump)) return false;
  jpeg_mem_src(cinfo, data, static_cast<unsigned long>(size));
  jpeg_read_header(cinfo, TRUE);
  if (static_cast<double>(cinfo->image_width) * static_cast<double>(cinfo->image_height) >
      kMaxPixels) {
    std::snprintf(errors->message, sizeof(errors->message), "image of %ux%u pixels is too large",
                  cinfo->image_width, cinfo->image_height);
    return false;
  }
  cinfo->scale_num = 1;
  cinfo->scale_denom = 8;
  cinfo->dct_method = JDCT_IFAST;
  cinfo->do_fancy_upsampling = FALSE;
  if (cinfo->jpeg_color_space == JCS_YCbCr || cinfo->jpeg_color_space == JCS_GRAYSCALE)
    cinfo->out_color_space = JCS_GRAYSCALE;
  jpeg_start_decompress(cinfo);
  row.resize(static_cast<std::size_t>(cinfo->output_width) * cinfo->output_components);
  JSAMPROW rows[1] = {row.data()};
  while (cinfo->output_scanline < cinfo->output_height) jpeg_read_scanlines(cinfo, rows, 1);
  jpeg_finish_decompress(cinfo);  // reads on to the end-of-image marker: extraneous data warns
  return true;
}

bool is_jpeg(std::span<const std::uint8_t> bytes) {
  return bytes.size() >= 2 && bytes[0] == 0xff && bytes[1] == 0xd8;  // SOI marker
}

}  // namespace

std::string jpeg_damage(std::span<const std::uint8_t> bytes) {
  jpeg_decompress_struct cinfo{};
  StrictJpegErrors errors{};
  cinfo.err = jpeg_std_error(&errors.mgr);
  errors.mgr.error_exit = fail_jpeg;
  errors.mgr.emit_message = on_jpeg_message;
  jpeg_create_decompress(&cinfo);
  std::vector<JSAMPLE> row;  // outside read_jpeg_strictly: longjmp skips no destructor
  const bool ok = read_jpeg_strictly(&cinfo, &errors, bytes.data(), bytes.size(), row);
  jpeg_destroy_decompress(&cinfo);
  if (ok) return "";
  return std::string("JPEG: ") + errors.message;
}

DecodedImage decode_image(std::span<const std::uint8_t> bytes, ImageMode mode) {
  DecodedImage out;
  if (bytes.empty()) {
    out.error = "no data (empty file)";
    return out;
  }
  if (bytes.size() > static_cast<std::size_t>(std::numeric_limits<int>::max())) {
    out.error = "larger than 2 GiB";
    return out;
  }
  if (is_jpeg(bytes)) {
    out.error = jpeg_damage(bytes);
    if (!out.error.empty()) return out;
  }
  int flags = cv::IMREAD_UNCHANGED;
  if (mode == ImageMode::kColor) flags = cv::IMREAD_COLOR;
  if (mode == ImageMode::kGray) flags = cv::IMREAD_GRAYSCALE;
  // imdecode only reads the buffer; the cast is for cv::Mat's constructor.
  const cv::Mat encoded(1, static_cast<int>(bytes.size()), CV_8U,
                        const_cast<std::uint8_t*>(bytes.data()));
  try {
    out.image = cv::imdecode(encoded, flags);
  } catch (const cv::Exception& e) {
    out.image.release();
    out.error = e.what();
    return out;
  }
  if (out.image.empty()) {
    out.error = "empty, truncated or not an image";
    return out;
  }
  if (mode == ImageMode::kAsIs && out.image.channels() == 4)
    cv::cvtColor(out.image, out.image, cv::COLOR_BGRA2BGR);
  return out;
}

cv::Mat load_image(const std::filesystem::path& path, ImageMode mode) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw FileError(path, "no such image file");
  if (std::filesystem::is_directory(path, ec)) throw FileError(path, "is a folder, not an image");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, "cannot be read");
  const std::vector<std::uint8_t> bytes{std::istreambuf_iterator<char>(in),
                                        std::istreambuf_iterator<char>()};
  if (in.bad()) throw FileError(path, "cannot be read");
  const DecodedImage d = decode_image(bytes, mode);
  if (!d.error.empty()) throw FileError(path, "cannot decode image: " + d.error);
  return d.image;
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
