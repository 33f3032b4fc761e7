// Stereo image pairs from two file globs, matched by the number in the file names
// ("left07.jpg" pairs with "right7.png": the last run of digits in the stem, as an integer).
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace headloc {

struct ImagePair {
  long index = 0;  // the number both file names carry
  std::filesystem::path left, right;
};

// Files matching a shell glob (POSIX glob(3): *, ?, [...]), sorted. Throws Error if none match
// ("--left 'calib/l*.png' matches no file"). what names the option in the message.
std::vector<std::filesystem::path> expand_glob(const std::string& pattern, const std::string& what);

// The number in a file name (last run of digits in the stem), or -1 when it has none.
long file_number(const std::filesystem::path& path);

// Pairs the files by number, sorted by number. Throws Error when the counts differ, a file has no
// number, two files on one side share a number, or a number has no partner on the other side.
std::vector<ImagePair> match_pairs(const std::vector<std::filesystem::path>& left,
                                   const std::vector<std::filesystem::path>& right);

}  // namespace headloc
