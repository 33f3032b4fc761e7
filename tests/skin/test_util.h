// Helpers shared by the skin tests.
#pragma once

#include <unistd.h>

#include <filesystem>
#include <functional>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/skin/skin_model.h"

namespace headloc::skin_test {

namespace fs = std::filesystem;

// The message of the headloc::Error fn throws, or "" if it throws none.
inline std::string message(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const Error& e) {
    return e.what();
  }
  return "";
}

#define EXPECT_MESSAGE_HAS(fn, text)                                                               \
  EXPECT_NE(::headloc::skin_test::message(fn).find(text), std::string::npos)                       \
      << "message: '" << ::headloc::skin_test::message(fn) << "', expected to contain '" << (text) \
      << "'"

// A fresh folder under the temp dir, removed by the destructor.
class TempDir {
 public:
  explicit TempDir(const std::string& name)
      : path_(fs::temp_directory_path() /
              ("headloc_skin_" + name + "_" + std::to_string(::getpid()))) {
    fs::remove_all(path_);
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  const fs::path& path() const { return path_; }
  fs::path operator/(const std::string& name) const { return path_ / name; }

 private:
  fs::path path_;
};

// A small likelihood-ratio model over normalized RGB with random counts (fixed seed), with
// skin mass near reddish colours so that classification is not trivial.
inline SkinModel random_model(uint64_t seed, std::array<int, 3> bins = {8, 8, 8}) {
  SkinModel m;
  m.color_space = SkinColorSpace::kNormalizedRgb;
  m.bins = bins;
  m.decision = SkinDecision::kLikelihoodRatio;
  m.threshold = 0.25;
  m.pseudo_count = 0.5;
  std::mt19937_64 rng(seed);
  const size_t n = static_cast<size_t>(m.bucket_count());
  m.skin_counts.resize(n);
  m.nonskin_counts.resize(n);
  for (size_t i = 0; i < n; ++i) {
    m.skin_counts[i] = static_cast<double>(rng() % 5 == 0 ? rng() % 1000 : 0);
    m.nonskin_counts[i] = static_cast<double>(rng() % 3 == 0 ? rng() % 1000 : 0);
  }
  m.skin_counts[0] += 1;
  m.nonskin_counts[0] += 1;
  m.training.created = "2026-01-01T00:00:00Z";
  m.training.command = "test";
  return m;
}

// A random BGR image (fixed seed).
inline cv::Mat random_bgr(int rows, int cols, uint64_t seed) {
  cv::Mat m(rows, cols, CV_8UC3);
  cv::RNG rng(seed);
  rng.fill(m, cv::RNG::UNIFORM, 0, 256);
  return m;
}

}  // namespace headloc::skin_test
