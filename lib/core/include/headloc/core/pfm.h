// PFM (portable float map) files, as Middlebury uses them for disparity.
//
// Header "Pf" (1 channel) or "PF" (3 channels), then "W H", then the scale whose sign gives the
// byte order (negative: little-endian), then raw float32 rows stored bottom to top. headloc writes
// "Pf", scale -1. Invalid disparities are +inf.
#pragma once

#include <filesystem>

#include <opencv2/core.hpp>

namespace headloc {

// Reads a PFM into CV_32FC1 ("Pf") or CV_32FC3 ("PF", channels in file order R G B), top row
// first. Throws FileError on a bad header, a non-positive size, or a truncated body.
cv::Mat read_pfm(const std::filesystem::path& path);

// Writes CV_32FC1 (or CV_32FC3) as little-endian PFM, atomically.
void write_pfm(const std::filesystem::path& path, const cv::Mat& image);

}  // namespace headloc
