#include "headloc/core/pfm.h"

#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <string>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr long kMaxSide = 1 << 15;  // refuse absurd headers before allocating

// Reads one whitespace-delimited header token, skipping '#' comments.
std::string token(std::istream& in) {
  std::string t;
  int c;
  while ((c = in.get()) != EOF) {
    if (c == '#') {
      while ((c = in.get()) != EOF && c != '\n') {
      }
      continue;
    }
    if (std::isspace(c)) {
      if (!t.empty()) break;
      continue;
    }
    t.push_back(static_cast<char>(c));
    if (t.size() > 64) break;
  }
  return t;
}

float byteswap(float v) {
  uint32_t u;
  std::memcpy(&u, &v, 4);
  u = __builtin_bswap32(u);
  std::memcpy(&v, &u, 4);
  return v;
}

}  // namespace

cv::Mat read_pfm(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw FileError(path, "cannot open PFM file");
  const std::string magic = token(in);
  int channels;
  if (magic == "Pf") {
    channels = 1;
  } else if (magic == "PF") {
    channels = 3;
  } else {
    throw FileError(path,
                    "not a PFM file (header '" + magic.substr(0, 8) + "', expected Pf or PF)");
  }
  const std::string ws = token(in), hs = token(in), ss = token(in);
  long w = 0, h = 0;
  double scale = 0;
  try {
    size_t pos = 0;
    w = std::stol(ws, &pos);
    if (pos != ws.size()) throw std::invalid_argument(ws);
    h = std::stol(hs, &pos);
    if (pos != hs.size()) throw std::invalid_argument(hs);
    scale = std::stod(ss, &pos);
    if (pos != ss.size()) throw std::invalid_argument(ss);
  } catch (const std::exception&) {
    throw FileError(path, "bad PFM header: size '" + ws + " " + hs + "', scale '" + ss + "'");
  }
  if (w <= 0 || h <= 0 || w > kMaxSide || h > kMaxSide)
    throw FileError(path, "bad PFM size " + std::to_string(w) + "x" + std::to_string(h));
  if (scale == 0 || !std::isfinite(scale))
    throw FileError(path, "bad PFM scale '" + ss + "' (its sign gives the byte order)");
  const bool file_little = scale < 0;
  const bool swap = file_little != (std::endian::native == std::endian::little);
  cv::Mat image(static_cast<int>(h), static_cast<int>(w), channels == 1 ? CV_32FC1 : CV_32FC3);
  const std::streamsize row_bytes = static_cast<std::streamsize>(w) * channels * 4;
  for (int r = image.rows - 1; r >= 0; --r) {
    in.read(reinterpret_cast<char*>(image.ptr<float>(r)), row_bytes);
    if (in.gcount() != row_bytes)
      throw FileError(path, "truncated PFM: expected " + std::to_string(w * h * channels * 4) +
                                " bytes of data for " + std::to_string(w) + "x" +
                                std::to_string(h) + "x" + std::to_string(channels));
    if (swap) {
      float* p = image.ptr<float>(r);
      for (long i = 0; i < w * channels; ++i) p[i] = byteswap(p[i]);
    }
  }
  return image;
}

void write_pfm(const std::filesystem::path& path, const cv::Mat& image) {
  if (image.empty() || (image.type() != CV_32FC1 && image.type() != CV_32FC3))
    throw Error("write_pfm: " + path.string() +
                ": expected a non-empty CV_32FC1 or CV_32FC3 image");
  static_assert(std::endian::native == std::endian::little, "PFM writer assumes little-endian");
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    out << (image.channels() == 1 ? "Pf" : "PF") << "\n"
        << image.cols << " " << image.rows << "\n-1\n";
    const std::streamsize row_bytes =
        static_cast<std::streamsize>(image.cols) * image.channels() * 4;
    for (int r = image.rows - 1; r >= 0; --r)
      out.write(reinterpret_cast<const char*>(image.ptr<float>(r)), row_bytes);
    out.flush();
    if (!out) throw FileError(path, "write failed");
  });
}

}  // namespace headloc
