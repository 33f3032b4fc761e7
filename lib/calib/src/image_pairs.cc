#include "headloc/calib/image_pairs.h"

#include <glob.h>

#include <algorithm>
#include <cctype>
#include <map>

#include "headloc/core/error.h"

namespace headloc {
namespace {

std::map<long, std::filesystem::path> by_number(const std::vector<std::filesystem::path>& files,
                                                const std::string& side) {
  std::map<long, std::filesystem::path> out;
  for (const auto& f : files) {
    const long n = file_number(f);
    if (n < 0)
      throw Error(side + " image " + f.string() +
                  " has no number in its name: pairs are matched by the number in the file names");
    const auto [it, inserted] = out.emplace(n, f);
    if (!inserted)
      throw Error(side + " images " + it->second.string() + " and " + f.string() +
                  " carry the same number " + std::to_string(n));
  }
  return out;
}

}  // namespace

std::vector<std::filesystem::path> expand_glob(const std::string& pattern,
                                               const std::string& what) {
  glob_t g{};
  const int rc = ::glob(pattern.c_str(), 0, nullptr, &g);
  std::vector<std::filesystem::path> files;
  if (rc == 0)
    for (size_t i = 0; i < g.gl_pathc; ++i) {
      std::filesystem::path p(g.gl_pathv[i]);
      if (std::filesystem::is_regular_file(p)) files.push_back(p);
    }
  globfree(&g);
  if (files.empty()) throw Error(what + " '" + pattern + "' matches no file");
  std::sort(files.begin(), files.end());
  return files;
}

long file_number(const std::filesystem::path& path) {
  const std::string stem = path.stem().string();
  size_t end = stem.size();
  while (end > 0 && !std::isdigit(static_cast<unsigned char>(stem[end - 1]))) --end;
  if (end == 0) return -1;
  size_t begin = end;
  while (begin > 0 && std::isdigit(static_cast<unsigned char>(stem[begin - 1]))) --begin;
  const std::string digits = stem.substr(begin, std::min<size_t>(end - begin, 15));
  return std::stol(digits);
}

std::vector<ImagePair> match_pairs(const std::vector<std::filesystem::path>& left,
                                   const std::vector<std::filesystem::path>& right) {
  if (left.size() != right.size())
    throw Error("the left glob matches " + std::to_string(left.size()) +
                " files and the right glob " + std::to_string(right.size()) +
                ": every left image needs a right image with the same number");
  const auto l = by_number(left, "left");
  const auto r = by_number(right, "right");
  std::vector<ImagePair> pairs;
  for (const auto& [n, path] : l) {
    const auto it = r.find(n);
    if (it == r.end())
      throw Error("left image " + path.string() + " (number " + std::to_string(n) +
                  ") has no right image with the same number");
    pairs.push_back({n, path, it->second});
  }
  return pairs;
}

}  // namespace headloc
