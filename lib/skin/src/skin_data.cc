// Training inputs: photo/mask pairing and loading, rects files, pixel tables.
#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_training.h"

namespace headloc {
namespace fs = std::filesystem;
namespace {

// Mask values in (kBlackMax, kWhiteMin) are "grey"; so are colour pixels whose channels differ by
// more than kMaxChannelSpread.
constexpr int kBlackMax = 32;
constexpr int kWhiteMin = 223;
constexpr int kMaxChannelSpread = 32;

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool is_photo_extension(const fs::path& p) {
  static constexpr const char* kExt[] = {".jpg",  ".jpeg", ".png", ".bmp", ".tif",
                                         ".tiff", ".ppm",  ".pgm", ".webp"};
  const std::string e = lower(p.extension().string());
  return std::any_of(std::begin(kExt), std::end(kExt), [&](const char* x) { return e == x; });
}

std::string percent_text(double share) { return significant(100 * share, 3) + "%"; }

bool parse_int(const std::string& s, int& v) {
  const char* b = s.data();
  const char* e = b + s.size();
  auto [p, ec] = std::from_chars(b, e, v);
  return ec == std::errc() && p == e;
}

std::vector<std::string> split_fields(const std::string& line, const char* separators) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : line) {
    if (std::strchr(separators, c) != nullptr) {
      if (!cur.empty()) out.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}

FileError line_error(const fs::path& path, int line, const std::string& what) {
  return FileError(path.string() + ":" + std::to_string(line), what);
}

}  // namespace

void SkinMaskOptions::validate() const {
  require_option(max_grey_share >= 0 && max_grey_share <= 1, "max_grey_share",
                 std::to_string(max_grey_share), "0..1");
}

SkinPairing pair_skin_photos(const std::vector<fs::path>& image_dirs,
                             const std::vector<fs::path>& mask_dirs) {
  if (image_dirs.empty()) throw OptionError("images: no --images folder given");
  if (mask_dirs.empty()) throw OptionError("masks: no --masks folder given");
  for (const auto& d : mask_dirs)
    if (!fs::is_directory(d)) throw FileError(d, "no such folder (--masks)");
  SkinPairing out;
  for (size_t g = 0; g < image_dirs.size(); ++g) {
    const fs::path& dir = image_dirs[g];
    if (!fs::is_directory(dir)) throw FileError(dir, "no such folder (--images)");
    std::vector<fs::path> photos;
    for (const auto& entry : fs::directory_iterator(dir))
      if (entry.is_regular_file() && is_photo_extension(entry.path()))
        photos.push_back(entry.path());
    std::sort(photos.begin(), photos.end());
    if (photos.empty()) throw FileError(dir, "holds no photo (.jpg, .jpeg, .png, .bmp, .tif ...)");
    for (const fs::path& photo : photos) {
      const std::string stem = photo.stem().string();
      std::optional<fs::path> mask;
      for (const auto& md : mask_dirs) {
        for (const std::string& name : {stem + ".png", stem + "_gt.png"}) {
          const fs::path candidate = md / name;
          std::error_code ec;
          if (fs::is_regular_file(candidate, ec) && !fs::equivalent(candidate, photo, ec)) {
            mask = candidate;
            break;
          }
        }
        if (mask) break;
      }
      if (!mask) {
        // A mask sitting in the photo folder (STEM_gt.png next to STEM.jpg) is not a photo.
        const bool is_mask_of_other =
            stem.size() > 3 && stem.substr(stem.size() - 3) == "_gt" &&
            std::any_of(photos.begin(), photos.end(), [&](const fs::path& p) {
              return p.stem().string() == stem.substr(0, stem.size() - 3);
            });
        if (!is_mask_of_other) out.unpaired.push_back(photo);
        continue;
      }
      out.pairs.push_back({stem, photo, *mask, static_cast<int>(g)});
    }
  }
  return out;
}

SkinPhoto load_skin_photo(const SkinPhotoPair& pair, const SkinMaskOptions& options) {
  options.validate();
  SkinPhoto out;
  out.name = pair.stem;
  out.group = pair.group;
  out.bgr = load_image(pair.image, ImageMode::kColor);
  cv::Mat m = load_image(pair.mask, ImageMode::kAsIs);
  if (m.size() != out.bgr.size())
    throw FileError(pair.mask, "mask is " + describe(m) + " but its photo " +
                                   pair.image.filename().string() + " is " + describe(out.bgr) +
                                   "; expected the same size");
  if (m.depth() == CV_16U) m.convertTo(m, CV_8U, 1.0 / 257);
  if (m.depth() != CV_8U)
    throw FileError(pair.mask,
                    "mask is " + describe(m) + "; expected an 8-bit black-and-white PNG");
  int64_t grey = 0;
  cv::Point first_grey(-1, -1);
  int first_value = 0;
  out.skin.create(m.size(), CV_8UC1);
  const int channels = m.channels();
  for (int y = 0; y < m.rows; ++y) {
    const uint8_t* p = m.ptr<uint8_t>(y);
    uint8_t* s = out.skin.ptr<uint8_t>(y);
    for (int x = 0; x < m.cols; ++x) {
      int mx = p[x * channels], mn = mx;
      for (int c = 1; c < channels; ++c) {
        mx = std::max<int>(mx, p[x * channels + c]);
        mn = std::min<int>(mn, p[x * channels + c]);
      }
      const bool is_grey = (mx > kBlackMax && mx < kWhiteMin) || mx - mn > kMaxChannelSpread;
      if (is_grey) {
        if (grey == 0) {
          first_grey = {x, y};
          first_value = mx;
        }
        ++grey;
      }
      s[x] = mx >= 128 ? 255 : 0;
    }
  }
  const double grey_share = static_cast<double>(grey) / static_cast<double>(m.total());
  if (grey_share > options.max_grey_share)
    throw FileError(pair.mask, "not a black-and-white mask: " + percent_text(grey_share) +
                                   " of its pixels are grey or coloured (first at (" +
                                   std::to_string(first_grey.x) + ", " +
                                   std::to_string(first_grey.y) + "), value " +
                                   std::to_string(first_value) +
                                   "); expected white = skin, "
                                   "black = not skin (at most " +
                                   percent_text(options.max_grey_share) + " grey)");
  if (cv::countNonZero(out.skin) == 0)
    throw FileError(pair.mask, "mask has no skin pixel (it is all black); expected white = skin");
  return out;
}

std::vector<SkinRect> read_skin_rects(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw FileError(path, "cannot open the rects file");
  const fs::path folder = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::vector<SkinRect> out;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    if (const auto hash = line.find('#'); hash != std::string::npos) line.resize(hash);
    const std::vector<std::string> f = split_fields(line, " \t\r");
    if (f.empty()) continue;
    if (f.size() != 5 && f.size() != 6)
      throw line_error(path, n,
                       "expected `IMAGE X Y WIDTH HEIGHT [skin|nonskin]`, got " +
                           std::to_string(f.size()) + " fields");
    SkinRect r;
    r.line = n;
    r.image = fs::path(f[0]).is_absolute() ? fs::path(f[0]) : (folder / f[0]).lexically_normal();
    int v[4];
    for (int i = 0; i < 4; ++i)
      if (!parse_int(f[static_cast<size_t>(i) + 1], v[i]))
        throw line_error(path, n,
                         "field " + std::to_string(i + 2) + " = '" + f[static_cast<size_t>(i) + 1] +
                             "': expected an integer");
    if (v[0] < 0 || v[1] < 0 || v[2] <= 0 || v[3] <= 0)
      throw line_error(path, n,
                       "rectangle " + std::to_string(v[0]) + " " + std::to_string(v[1]) + " " +
                           std::to_string(v[2]) + " " + std::to_string(v[3]) +
                           ": expected X, Y >= 0 and WIDTH, HEIGHT > 0");
    r.rect = cv::Rect(v[0], v[1], v[2], v[3]);
    if (f.size() == 6) {
      if (f[5] == "skin") {
        r.skin = true;
      } else if (f[5] == "nonskin") {
        r.skin = false;
      } else {
        throw line_error(path, n, "label '" + f[5] + "': expected skin or nonskin");
      }
    }
    out.push_back(r);
  }
  if (in.bad()) throw FileError(path, "read error");
  if (out.empty()) throw FileError(path, "holds no rectangle");
  return out;
}

void write_skin_rects(const std::vector<SkinRect>& rects, const fs::path& path) {
  const fs::path folder = path.has_parent_path() ? path.parent_path() : fs::path(".");
  std::ostringstream os;
  os << "# headloc skin rects: IMAGE X Y WIDTH HEIGHT skin|nonskin (IMAGE relative to this file)\n";
  for (const SkinRect& r : rects) {
    fs::path img = r.image.lexically_relative(folder);
    if (img.empty()) img = r.image;
    const std::string s = img.string();
    if (s.find_first_of(" \t#") != std::string::npos)
      throw FileError(path, "image path '" + s + "' contains a space, tab or '#'");
    os << s << " " << r.rect.x << " " << r.rect.y << " " << r.rect.width << " " << r.rect.height
       << " " << (r.skin ? "skin" : "nonskin") << "\n";
  }
  write_text_atomic(path, os.str());
}

SkinPixelTable read_skin_pixel_table(const fs::path& path) {
  std::ifstream in(path);
  if (!in) throw FileError(path, "cannot open the pixel table");
  SkinPixelTable t;
  std::string line;
  int n = 0;
  while (std::getline(in, line)) {
    ++n;
    const std::vector<std::string> f = split_fields(line, " \t,\r");
    if (f.empty()) continue;
    if (f.size() != 4)
      throw line_error(path, n,
                       "expected 4 fields `B G R label` (label 1 = skin, 2 = non-skin), "
                       "got " +
                           std::to_string(f.size()) + ": '" + line + "'");
    int v[4];
    for (int i = 0; i < 4; ++i)
      if (!parse_int(f[static_cast<size_t>(i)], v[i]))
        throw line_error(path, n,
                         "field " + std::to_string(i + 1) + " = '" + f[static_cast<size_t>(i)] +
                             "': expected an integer");
    for (int i = 0; i < 3; ++i)
      if (v[i] < 0 || v[i] > 255)
        throw line_error(
            path, n, std::string(1, "BGR"[i]) + " = " + std::to_string(v[i]) + ": expected 0..255");
    if (v[3] != 1 && v[3] != 2)
      throw line_error(path, n,
                       "label = " + std::to_string(v[3]) + ": expected 1 (skin) or 2 (non-skin)");
    t.bgr.emplace_back(static_cast<uint8_t>(v[0]), static_cast<uint8_t>(v[1]),
                       static_cast<uint8_t>(v[2]));
    t.skin.push_back(v[3] == 1 ? 1 : 0);
  }
  if (in.bad()) throw FileError(path, "read error");
  if (t.bgr.empty()) throw FileError(path, "holds no pixel row");
  return t;
}

void write_skin_pixel_table(const SkinPixelTable& table, const fs::path& path) {
  std::ostringstream os;
  for (size_t i = 0; i < table.bgr.size(); ++i)
    os << int{table.bgr[i][0]} << '\t' << int{table.bgr[i][1]} << '\t' << int{table.bgr[i][2]}
       << '\t' << (table.skin[i] ? 1 : 2) << "\n";
  write_text_atomic(path, os.str());
}

}  // namespace headloc
