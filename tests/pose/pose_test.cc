// The pose model on rendered heads: a tiny model trained on a few TRAIN-identity views beats a
// constant predictor on held-out TEST-identity views; the model file reads back to the same
// predictions; malformed files are rejected with a message naming the file; the shipped model
// beats a constant on held-back faces near 1 m and is less confident about poorly measured and
// unfamiliar windows; mirrored views, identity subsets, identity lists and sample files.
// (Rendering makes this a few-second test in Release: labelled no_asan.)
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <iterator>
#include <numeric>
#include <random>
#include <sstream>
#include <string>

#include <gtest/gtest.h>
#include <unistd.h>

#include "../common/rendered_scenes.h"
#include "../common/temp_dir.h"
#include "headloc/core/error.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/pose_data.h"
#include "headloc/testing/workcell_scene.h"

namespace headloc {
namespace {

using testing_scenes::bundled_heads;
using testing_scenes::workcell_textures;

namespace fs = std::filesystem;
const fs::path kModels = fs::path(HEADLOC_SOURCE_DIR) / "models";

// Near heads, yaw over the whole range, little pitch and roll, ideal depth (the renderer's exact
// disparity: the learning itself is under test here; what stereo noise does to it is pose_eval's
// subject, docs/pose.md).
PoseDataOptions tiny(std::vector<int> identities, int first_person, int people, int views) {
  PoseDataOptions o;
  o.scene.min_depth_m = 0.8;
  o.scene.max_depth_m = 1.6;
  o.scene.max_pitch_deg = 5;
  o.scene.max_roll_deg = 5;
  o.base_identities = std::move(identities);
  o.first_person = first_person;
  o.people = people;
  o.views_per_person = views;
  o.seed = 7;
  o.ideal_depth = true;
  return o;
}

struct Tiny {
  std::vector<PoseSample> train, calibration, test;
  PoseModel model;
};

// The tiny models' samples (no model): each model below trains on them.
const Tiny& tiny_samples() {
  static const Tiny t = [] {
    Tiny x;
    const PoseFeatureOptions f;
    x.train = make_pose_data(bundled_heads(), workcell_textures(), tiny({0, 1}, 0, 5, 16), {f})
                  .samples[0];
    x.calibration =
        make_pose_data(bundled_heads(), workcell_textures(), tiny({0, 1}, 5, 1, 12), {f})
            .samples[0];
    x.test = make_pose_data(bundled_heads(), workcell_textures(), tiny({2, 3}, 1000, 2, 12), {f})
                 .samples[0];
    return x;
  }();
  return t;
}

const Tiny& tiny_model() {
  static const Tiny t = [] {
    Tiny x = tiny_samples();
    const PoseFeatureOptions f;
    PoseTrainOptions o;
    o.features = f;
    o.pca_components = 16;
    o.c_grid = {30.0};
    o.gamma_factors = {0.5};
    x.model = PoseModel::train(x.train, x.calibration, o);
    return x;
  }();
  return t;
}

// The tiny model's samples with a kernel ridge regressor (one shared basis of 40 centres).
const Tiny& tiny_ridge_model() {
  static const Tiny t = [] {
    Tiny x = tiny_samples();
    PoseTrainOptions o;
    o.regressor = PoseRegressor::kKernelRidge;
    o.pca_components = 16;
    o.centres = 40;
    o.gamma_factors = {0.25, 0.5};
    o.ridge_grid = {1e-3, 1e-2};
    x.model = PoseModel::train(x.train, x.calibration, o);
    return x;
  }();
  return t;
}

// The small models' samples with features f (no model): 2 + 1 training and calibration persons
// of identities 0 and 1, one test person of identities 2 and 3.
Tiny small_samples(const PoseFeatureOptions& f) {
  Tiny x;
  x.train =
      make_pose_data(bundled_heads(), workcell_textures(), tiny({0, 1}, 0, 2, 8), {f}).samples[0];
  x.calibration =
      make_pose_data(bundled_heads(), workcell_textures(), tiny({0, 1}, 2, 1, 6), {f}).samples[0];
  x.test = make_pose_data(bundled_heads(), workcell_textures(), tiny({2, 3}, 1000, 1, 4), {f})
               .samples[0];
  return x;
}

// The small kernel ridge model's training options, on features f.
PoseTrainOptions small_ridge_options(const PoseFeatureOptions& f) {
  PoseTrainOptions o;
  o.features = f;
  o.regressor = PoseRegressor::kKernelRidge;
  o.pca_components = 8;
  o.centres = 10;
  o.gamma_factors = {0.5};
  o.ridge_grid = {1e-2};
  return o;
}

// A smaller model for the file and input tests (what it predicts does not matter there).
const Tiny& small_model(PoseRegressor regressor = PoseRegressor::kSvr) {
  static const Tiny svr = [] {
    const PoseFeatureOptions f;
    Tiny x = small_samples(f);
    PoseTrainOptions o;
    o.features = f;
    o.pca_components = 8;
    o.c_grid = {30.0};
    o.gamma_factors = {0.5};
    x.model = PoseModel::train(x.train, x.calibration, o);
    return x;
  }();
  static const Tiny ridge = [] {
    Tiny x = svr;
    x.model = PoseModel::train(x.train, x.calibration, small_ridge_options({}));
    return x;
  }();
  return regressor == PoseRegressor::kSvr ? svr : ridge;
}

// Made again after a test removed it; removed at the program's end (temp_dir.h).
fs::path temp_dir() {
  static const fs::path d = test::process_temp_dir("headloc_pose_test");
  fs::create_directories(d);
  return d;
}

std::string read_text(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}
void write_text(const fs::path& p, const std::string& text) { std::ofstream(p) << text; }

TEST(PoseData, TruthAnglesFollowTheHeadRotationAndPersonsDiffer) {
  PoseSceneOptions o;
  o.sensor_effects = false;
  const PoseView a = render_pose_view(bundled_heads(), {0, 1}, 0, 0, 3, workcell_textures(), o);
  const PoseView b = render_pose_view(bundled_heads(), {0, 1}, 0, 0, 3, workcell_textures(), o);
  EXPECT_EQ(cv::norm(a.scene.left, b.scene.left, cv::NORM_INF), 0.0);  // deterministic
  EXPECT_LE(std::abs(a.angles_deg[0]), 90.0);
  EXPECT_LE(std::abs(a.angles_deg[1]), 45.0 + 3.0);  // + the camera's elevation
  EXPECT_LE(std::abs(a.angles_deg[2]), 30.0);
  EXPECT_GE(a.center_true[2], 0.7 - 0.2);
  EXPECT_LE(a.center_true[2], 4.0 + 0.2);
  EXPECT_GT(a.scene.heads[0].visible_pixels, 100);
  const PoseView c = render_pose_view(bundled_heads(), {0, 1}, 1, 0, 3, workcell_textures(), o);
  EXPECT_NE(a.angles_deg, c.angles_deg);
}

TEST(PoseData, PersonsMixTheirOwnSubsetOfTheIdentities) {
  PoseSceneOptions o;
  o.sensor_effects = false;
  o.identities_per_person = 1;
  // Person 0 mixing one of {0, 1, 2, 3} looks like the same person mixing only that identity:
  // find it among the four.
  const PoseView a =
      render_pose_view(bundled_heads(), {0, 1, 2, 3}, 0, 0, 3, workcell_textures(), o);
  int same = 0;
  for (int i = 0; i < 4; ++i) {
    const PoseView b = render_pose_view(bundled_heads(), {i}, 0, 0, 3, workcell_textures(), o);
    same += cv::norm(a.scene.left, b.scene.left, cv::NORM_INF) == 0.0 ? 1 : 0;
  }
  EXPECT_EQ(same, 1);
  o.identities_per_person = -1;
  EXPECT_THROW(o.validate(), OptionError);
}

TEST(PoseData, MirroredViewsNegateYawAndRollAndFlipTheDepthCells) {
  PoseDataOptions o = tiny({0, 1}, 0, 1, 2);
  o.scene.max_roll_deg = 20;
  o.mirror = true;
  const PoseFeatureOptions f;
  const auto got = make_pose_data(bundled_heads(), workcell_textures(), o, {f}).samples[0];
  ASSERT_EQ(got.size(), 4u);  // view 0, its mirror, view 1, its mirror
  for (size_t i = 0; i < 4; i += 2) {
    const PoseSample& a = got[i];
    const PoseSample& m = got[i + 1];
    EXPECT_EQ(m.angles_deg[0], -a.angles_deg[0]);
    EXPECT_EQ(m.angles_deg[1], a.angles_deg[1]);
    EXPECT_EQ(m.angles_deg[2], -a.angles_deg[2]);
    EXPECT_NEAR(m.depth_m, a.depth_m, 0.01);
    // The mirror's 10 x 10 depth cells are the original's flipped left to right (to a pixel of
    // window placement), and far from the unflipped ones for a turned head.
    cv::Mat flipped;
    cv::flip(a.features.reshape(1, 10), flipped, 1);
    const double to_flipped = cv::norm(m.features.reshape(1, 10), flipped, cv::NORM_L1) / 100;
    EXPECT_LT(to_flipped, 0.05) << i;
    if (std::abs(a.angles_deg[0]) > 20) {
      EXPECT_GT(cv::norm(m.features, a.features, cv::NORM_L1) / 100, 2 * to_flipped) << i;
    }
  }
}

// `s` is another window of `given`'s view: marked jittered, the same angles, different features,
// the same head's depth.
void expect_other_window_of_view(const PoseSample& s, const PoseSample& given) {
  EXPECT_TRUE(s.jittered);
  EXPECT_EQ(s.angles_deg, given.angles_deg);
  EXPECT_GT(cv::norm(s.features, given.features, cv::NORM_L1), 0.5);
  EXPECT_NEAR(s.depth_m, given.depth_m, 0.05);
}

TEST(PoseData, JitteredCopiesShiftTheWindowOfTheSameViewAndLeaveTheViewsAlone) {
  PoseDataOptions o = tiny({0, 1}, 0, 1, 2);
  o.mirror = true;
  PoseFeatureOptions f;
  f.intensity = true;
  const auto plain = make_pose_data(bundled_heads(), workcell_textures(), o, {f}).samples[0];
  ASSERT_EQ(plain.size(), 4u);
  o.jitter_copies = 2;
  const auto got = make_pose_data(bundled_heads(), workcell_textures(), o, {f}).samples[0];
  // Per view: given centre, its mirror, then 2 copies each with its mirror.
  ASSERT_EQ(got.size(), 12u);
  for (size_t v = 0; v < 2; ++v) {
    const PoseSample& given = got[6 * v];
    // The view and its given centre are those without jitter (the copies draw from their own
    // stream), bit for bit.
    EXPECT_EQ(cv::norm(given.features, plain[2 * v].features, cv::NORM_INF), 0.0) << v;
    EXPECT_EQ(cv::norm(got[6 * v + 1].features, plain[2 * v + 1].features, cv::NORM_INF), 0.0);
    EXPECT_FALSE(given.jittered || got[6 * v + 1].jittered);
    for (size_t c = 1; c <= 2; ++c) {
      const PoseSample& copy = got[6 * v + 2 * c];
      const PoseSample& mirror = got[6 * v + 2 * c + 1];
      EXPECT_EQ(mirror.angles_deg[0], -given.angles_deg[0]);
      EXPECT_EQ(mirror.angles_deg[2], -given.angles_deg[2]);
      EXPECT_EQ(copy.identity, given.identity);
      EXPECT_TRUE(mirror.jittered);
      expect_other_window_of_view(copy, given);
    }
    EXPECT_GT(cv::norm(got[6 * v + 2].features, got[6 * v + 4].features, cv::NORM_L1), 0.5);
  }
  // Deterministic in (seed, person, view).
  const auto again = make_pose_data(bundled_heads(), workcell_textures(), o, {f}).samples[0];
  ASSERT_EQ(again.size(), got.size());
  for (size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(cv::norm(again[i].features, got[i].features, cv::NORM_INF), 0.0) << i;
  }
  o.jitter_copies = 17;
  EXPECT_THROW(make_pose_data(bundled_heads(), workcell_textures(), o, {f}), OptionError);
  o.jitter_copies = 1;
  o.jitter_sd_m = -0.01;
  EXPECT_THROW(make_pose_data(bundled_heads(), workcell_textures(), o, {f}), OptionError);
}

// Test-time shifts: after the given centre, its window moved by -+shift in x, y and -+2 shift in
// depth, the same view (its angles and head depth), marked jittered; the given centre unchanged.
TEST(PoseData, TestShiftsMoveTheGivenCentresWindow) {
  PoseDataOptions o = tiny({0, 1}, 0, 1, 2);
  PoseFeatureOptions f;
  f.intensity = true;
  const auto plain = make_pose_data(bundled_heads(), workcell_textures(), o, {f}).samples[0];
  ASSERT_EQ(plain.size(), 2u);
  o.test_shift_m = 0.015;
  const auto got = make_pose_data(bundled_heads(), workcell_textures(), o, {f}).samples[0];
  ASSERT_EQ(got.size(), 14u);
  for (size_t v = 0; v < 2; ++v) {
    const PoseSample& given = got[7 * v];
    EXPECT_EQ(cv::norm(given.features, plain[v].features, cv::NORM_INF), 0.0) << v;
    EXPECT_FALSE(given.jittered);
    for (size_t c = 1; c <= 6; ++c) {
      const PoseSample& s = got[7 * v + c];
      expect_other_window_of_view(s, given);
      // The offsets: the given centre's (the locator's error) plus the shift.
      const double e = 0.015;
      const cv::Vec3d shifts[6] = {{-e, 0, 0}, {e, 0, 0},      {0, -e, 0},
                                   {0, e, 0},  {0, 0, -2 * e}, {0, 0, 2 * e}};
      EXPECT_LT(cv::norm(s.window_offset_m - given.window_offset_m - shifts[c - 1]), 1e-12);
    }
    EXPECT_GT(cv::norm(given.window_offset_m), 0.0);
  }
  o.test_shift_m = 0.2;
  EXPECT_THROW(make_pose_data(bundled_heads(), workcell_textures(), o, {f}), OptionError);
}

TEST(PoseData, IdentityListsParseAndMalformedOnesAreRejected) {
  EXPECT_EQ(parse_identity_list("0,1,4-7,29", "--ids"), (std::vector<int>{0, 1, 4, 5, 6, 7, 29}));
  EXPECT_EQ(parse_identity_list("3", "--ids"), (std::vector<int>{3}));
  for (const char* bad : {"", ",", "1,", "a", "1-", "-2", "5-3", "1,,2", "1.5", " 1", "1-2-3"}) {
    try {
      parse_identity_list(bad, "--ids");
      ADD_FAILURE() << "'" << bad << "' accepted";
    } catch (const OptionError& e) {
      EXPECT_NE(std::string(e.what()).find("--ids"), std::string::npos) << e.what();
    }
  }
}

TEST(PoseData, SampleFilesReadBackAndMalformedOnesAreRejected) {
  std::vector<std::vector<PoseSample>> sets(2);
  for (int i = 0; i < 5; ++i) {
    PoseSample s;
    s.features = cv::Mat(1, 3 + 2 * (i % 1), CV_32F, cv::Scalar(0.5 * i));
    s.angles_deg = {10.0 * i, -3.0, 2.5};
    s.depth_m = 1.0 + i;
    s.measured_share = 0.1 * i;
    s.identity = 100 + i;
    s.window_offset_m = {0.01 * i, -0.002, 0.03};
    s.jittered = i % 2 == 1;
    sets[0].push_back(s);
  }
  const fs::path dir = temp_dir();
  const fs::path p = dir / "samples.yml.gz";
  write_pose_samples(p, sets);
  const auto r = read_pose_samples(p);
  ASSERT_EQ(r.size(), 2u);
  ASSERT_EQ(r[0].size(), 5u);
  EXPECT_TRUE(r[1].empty());
  for (size_t i = 0; i < 5; ++i) {
    EXPECT_EQ(cv::norm(r[0][i].features, sets[0][i].features, cv::NORM_INF), 0.0);
    EXPECT_EQ(r[0][i].angles_deg, sets[0][i].angles_deg);
    EXPECT_EQ(r[0][i].depth_m, sets[0][i].depth_m);
    EXPECT_EQ(r[0][i].measured_share, sets[0][i].measured_share);
    EXPECT_EQ(r[0][i].identity, sets[0][i].identity);
    EXPECT_EQ(r[0][i].window_offset_m, sets[0][i].window_offset_m);
    EXPECT_EQ(r[0][i].jittered, sets[0][i].jittered);
  }
  const fs::path plain = dir / "samples.yml";
  write_pose_samples(plain, sets);
  const std::string text = read_text(plain);
  const auto rejected = [&](const std::string& content, const std::string& says) {
    const fs::path q = dir / "bad.yml";
    write_text(q, content);
    try {
      read_pose_samples(q);
      ADD_FAILURE() << content.substr(0, 80) << " accepted";
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find("bad.yml"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    }
  };
  const auto replaced = [&](const std::string& from, const std::string& to) {
    std::string s = text;
    const size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return s.replace(at, from.size(), to);
  };
  rejected("", "");
  rejected("garbage : [", "");
  rejected(replaced("headloc-pose-samples", "headloc-pose-model"), "format");
  rejected(replaced("sets: 2", "sets: 0"), "sets");
  rejected(replaced("sets: 2", "sets: 3"), "set 2");
  rejected(replaced("cols: 10", "cols: 5"), "");
  // A version 1 file has 6 meta columns (no window offset), version 2 nine (no jittered flag):
  // 10 are wrong there.
  rejected(replaced("version: 3", "version: 1"), "n x 6 double");
  rejected(replaced("version: 3", "version: 2"), "n x 9 double");
  rejected(replaced("version: 3", "version: 4"), "version 4");
  rejected(text.substr(0, text.size() / 2), "");
  fs::remove_all(dir);
}

void expect_tiny_beats_a_constant(const Tiny& t) {
  ASSERT_GE(t.train.size(), 40u);
  ASSERT_GE(t.test.size(), 15u);
  double mean_yaw = 0;
  for (const PoseSample& s : t.train) mean_yaw += s.angles_deg[0];
  mean_yaw /= static_cast<double>(t.train.size());
  double model_err = 0, constant_err = 0;
  for (const PoseSample& s : t.test) {
    const PoseEstimate e = t.model.predict(s.features, s.depth_m, s.measured_share);
    model_err += std::abs(e.angles_deg[0] - s.angles_deg[0]);
    constant_err += std::abs(mean_yaw - s.angles_deg[0]);
    for (int a = 0; a < 3; ++a) {
      EXPECT_GT(e.confidence[a], 0.0);
      EXPECT_LE(e.confidence[a], 1.0);
      EXPECT_GE(e.sigma_deg[a], 0.5);
    }
  }
  model_err /= static_cast<double>(t.test.size());
  constant_err /= static_cast<double>(t.test.size());
  EXPECT_LT(model_err, 0.6 * constant_err)
      << "model " << model_err << " deg, constant " << constant_err << " deg";
}

TEST(PoseModel, TinyModelBeatsAConstantPredictorOnHeldOutIdentities) {
  expect_tiny_beats_a_constant(tiny_model());
}

TEST(PoseModel, TinyKernelRidgeModelBeatsAConstantPredictorOnHeldOutIdentities) {
  const Tiny& t = tiny_ridge_model();
  EXPECT_EQ(t.model.regressor(), PoseRegressor::kKernelRidge);
  EXPECT_EQ(t.model.basis_size(), 40);
  expect_tiny_beats_a_constant(t);
}

void expect_same_predictions(const PoseModel& m, const PoseModel& r,
                             const std::vector<PoseSample>& samples) {
  ASSERT_FALSE(samples.empty());
  for (const PoseSample& s : samples) {
    const PoseEstimate a = m.predict(s.features, s.depth_m, s.measured_share);
    const PoseEstimate b = r.predict(s.features, s.depth_m, s.measured_share);
    for (int k = 0; k < 3; ++k) {
      EXPECT_NEAR(a.angles_deg[k], b.angles_deg[k], 1e-3);
      EXPECT_NEAR(a.confidence[k], b.confidence[k], 1e-6);
    }
    EXPECT_NEAR(a.window_offset_m[0], b.window_offset_m[0], 1e-6);
    EXPECT_NEAR(a.window_offset_m[1], b.window_offset_m[1], 1e-6);
  }
}

TEST(PoseModel, FileReadsBackToTheSamePredictions) {
  for (const PoseRegressor reg : {PoseRegressor::kSvr, PoseRegressor::kKernelRidge}) {
    const Tiny& t = small_model(reg);
    const fs::path p = temp_dir() / "model.yml";
    t.model.write(p);
    const PoseModel r = PoseModel::read(p);
    EXPECT_EQ(r.regressor(), reg);
    EXPECT_EQ(r.basis_size(), t.model.basis_size());
    expect_same_predictions(t.model, r, t.test);
    fs::remove_all(p.parent_path());
  }
}

// A model on the grey window's pixels (PoseFeatureOptions::pixels) writes the flag and reads back
// with it and the same predictions; a HOG model's file has no such key.
TEST(PoseModel, PixelModelsReadBackWithTheirFeatures) {
  PoseFeatureOptions f;
  f.intensity = true;
  f.pixels = true;
  const Tiny x = small_samples(f);
  ASSERT_FALSE(x.train.empty());
  ASSERT_EQ(x.train[0].features.cols, pose_feature_count(f));
  const PoseModel m = PoseModel::train(x.train, x.calibration, small_ridge_options(f));
  const fs::path p = temp_dir() / "pixels.yml";
  m.write(p);
  std::ifstream in(p);
  const std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  EXPECT_NE(text.find("pixels: 1"), std::string::npos);
  const PoseModel r = PoseModel::read(p);
  EXPECT_TRUE(r.feature_options().pixels);
  expect_same_predictions(m, r, x.test);
  const fs::path q = temp_dir() / "hog.yml";
  small_model(PoseRegressor::kKernelRidge).model.write(q);
  std::ifstream hog(q);
  const std::string hog_text((std::istreambuf_iterator<char>(hog)),
                             std::istreambuf_iterator<char>());
  EXPECT_EQ(hog_text.find("pixels"), std::string::npos);
  fs::remove_all(p.parent_path());
  fs::remove_all(q.parent_path());
}

// A version 1 file (before the kernel ridge: no `regressor` key, always SVR) still reads.
TEST(PoseModel, Version1FilesStillRead) {
  const Tiny& t = small_model();
  const fs::path p = temp_dir() / "v1.yml";
  t.model.write(p);
  std::string text = read_text(p);
  text.replace(text.find("version: 7"), 10, "version: 1");
  text.replace(text.find("regressor: svr"), 14, "");
  write_text(p, text);
  const PoseModel r = PoseModel::read(p);
  EXPECT_EQ(r.regressor(), PoseRegressor::kSvr);
  expect_same_predictions(t.model, r, t.test);
  fs::remove_all(p.parent_path());
}

// Synthetic samples for the yaw experts' mechanics (no rendering: milliseconds): 100 features
// that are smooth functions of the angles plus noise, yaw over -90..90.
std::vector<PoseSample> synthetic_samples(int n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> yaw(-90, 90), small(-20, 20), unit(0, 1);
  std::normal_distribution<double> noise(0, 0.1);
  std::vector<PoseSample> out;
  for (int i = 0; i < n; ++i) {
    PoseSample s;
    s.angles_deg = {yaw(rng), small(rng), small(rng)};
    s.features.create(1, pose_feature_count(PoseFeatureOptions{}), CV_32F);
    for (int j = 0; j < s.features.cols; ++j) {
      const double a = s.angles_deg[j % 3] * 3.14159265358979 / 180.0;
      s.features.at<float>(j) =
          static_cast<float>(std::sin(a * (1 + j % 4) + 0.3 * j) + noise(rng));
    }
    s.depth_m = 1 + 2 * unit(rng);
    s.measured_share = 0.5 + 0.5 * unit(rng);
    s.identity = i / 10;
    out.push_back(std::move(s));
  }
  return out;
}

struct ExpertPair {
  std::vector<PoseSample> train, calibration, test;
  PoseModel coarse, fine;
};

// The same kernel ridge model without and with the coarse-to-fine yaw (side experts on the
// same basis).
const ExpertPair& expert_pair() {
  static const ExpertPair p = [] {
    ExpertPair x;
    x.train = synthetic_samples(300, 1);
    x.calibration = synthetic_samples(100, 2);
    x.test = synthetic_samples(100, 3);
    PoseTrainOptions o;
    o.regressor = PoseRegressor::kKernelRidge;
    o.pca_components = 16;
    o.centres = 60;
    o.gamma_factors = {0.25, 0.5};
    o.ridge_grid = {1e-3, 1e-2};
    x.coarse = PoseModel::train(x.train, x.calibration, o);
    o.yaw_experts = true;
    o.yaw_takeover_grid = {20.0, 30.0, 40.0};
    x.fine = PoseModel::train(x.train, x.calibration, o);
    return x;
  }();
  return p;
}

// The experts change the yaw only where the coarse yaw is beyond the takeover, never pitch or
// roll, and the coarse part is the model without experts; the file keeps them (version 3).
TEST(PoseModel, YawExpertsTakeOverOnlyBeyondTheirTakeoverAndReadBack) {
  const ExpertPair& x = expert_pair();
  const double t = x.fine.yaw_takeover_deg();
  ASSERT_GT(t, 0) << "the experts did not beat the coarse yaw on the calibration samples";
  EXPECT_EQ(x.coarse.yaw_takeover_deg(), 0.0);
  EXPECT_NE(x.fine.regressor_summary().find("yaw experts"), std::string::npos);
  int below = 0, beyond = 0;
  double coarse_extreme = 0, fine_extreme = 0;
  int extreme = 0;
  for (const std::vector<PoseSample>* set : {&x.train, &x.test}) {
    for (const PoseSample& s : *set) {
      const PoseEstimate a = x.coarse.predict(s.features, s.depth_m, s.measured_share);
      const PoseEstimate b = x.fine.predict(s.features, s.depth_m, s.measured_share);
      if (set == &x.test && std::abs(s.angles_deg[0]) > 60) {
        coarse_extreme += std::abs(a.angles_deg[0] - s.angles_deg[0]);
        fine_extreme += std::abs(b.angles_deg[0] - s.angles_deg[0]);
        ++extreme;
      }
      EXPECT_EQ(a.angles_deg[1], b.angles_deg[1]);
      EXPECT_EQ(a.angles_deg[2], b.angles_deg[2]);
      if (std::abs(a.angles_deg[0]) < t - kYawBlendDeg / 2) {
        EXPECT_EQ(a.angles_deg[0], b.angles_deg[0]);
        ++below;
      } else if (std::abs(a.angles_deg[0]) > t + kYawBlendDeg / 2) {
        EXPECT_NE(a.angles_deg[0], b.angles_deg[0]);
        ++beyond;
      }
    }
  }
  EXPECT_GT(below, 5);
  EXPECT_GT(beyond, 5);
  // Where they are for: the extreme yaws of unseen samples come out better.
  ASSERT_GT(extreme, 10);
  EXPECT_LT(fine_extreme, coarse_extreme) << extreme << " samples beyond 60 deg";
  const fs::path p = temp_dir() / "experts.yml";
  x.fine.write(p);
  const PoseModel r = PoseModel::read(p);
  EXPECT_EQ(r.yaw_takeover_deg(), t);
  EXPECT_EQ(r.yaw_blend_deg(), x.fine.yaw_blend_deg());
  expect_same_predictions(x.fine, r, x.test);
  expect_same_predictions(x.fine, r, x.train);
  fs::remove_all(p.parent_path());
}

// A version 2 kernel ridge file (before the yaw experts) still reads, without experts.
TEST(PoseModel, Version2KernelRidgeFilesStillRead) {
  const Tiny& t = small_model(PoseRegressor::kKernelRidge);
  const fs::path p = temp_dir() / "v2.yml";
  t.model.write(p);
  std::string text = read_text(p);
  text.replace(text.find("version: 7"), 10, "version: 2");
  const size_t at = text.find("yaw_takeover_deg: 0");
  ASSERT_NE(at, std::string::npos);
  text.erase(at, text.find('\n', at) + 1 - at);
  write_text(p, text);
  const PoseModel r = PoseModel::read(p);
  EXPECT_EQ(r.regressor(), PoseRegressor::kKernelRidge);
  EXPECT_EQ(r.yaw_takeover_deg(), 0.0);
  expect_same_predictions(t.model, r, t.test);
  fs::remove_all(p.parent_path());
}

// A version 3 file (yaw experts, no blend width) reads with the blend of version 3
// (kYawBlendDeg) and predicts as the version 4 file with that width.
TEST(PoseModel, Version3YawExpertFilesStillRead) {
  const PoseModel& m = expert_pair().fine;
  ASSERT_GT(m.yaw_takeover_deg(), 0);
  ASSERT_EQ(m.yaw_blend_deg(), kYawBlendDeg);
  const fs::path p = temp_dir() / "v3.yml";
  m.write(p);
  std::string text = read_text(p);
  text.replace(text.find("version: 7"), 10, "version: 3");
  const size_t at = text.find("yaw_blend_deg:");
  ASSERT_NE(at, std::string::npos);
  text.erase(at, text.find('\n', at) + 1 - at);
  write_text(p, text);
  const PoseModel r = PoseModel::read(p);
  EXPECT_EQ(r.yaw_takeover_deg(), m.yaw_takeover_deg());
  EXPECT_EQ(r.yaw_blend_deg(), kYawBlendDeg);
  expect_same_predictions(m, r, expert_pair().test);
  fs::remove_all(p.parent_path());
}

// A soft blend (a wide W): the experts get a share from T - W / 2 on, all of the yaw only from
// T + W / 2; the chosen width is kept in the file (version 4).
TEST(PoseModel, SoftYawBlendIsChosenAndReadBack) {
  const ExpertPair& x = expert_pair();
  PoseTrainOptions o;
  o.regressor = PoseRegressor::kKernelRidge;
  o.pca_components = 16;
  o.centres = 60;
  o.gamma_factors = {0.25, 0.5};
  o.ridge_grid = {1e-3, 1e-2};
  o.yaw_experts = true;
  o.yaw_takeover_grid = {40.0};
  o.yaw_blend_grid = {40.0};
  PoseTrainReport report;
  const PoseModel soft = PoseModel::train(x.train, x.calibration, o, &report);
  ASSERT_EQ(soft.yaw_takeover_deg(), 40.0);
  EXPECT_EQ(soft.yaw_blend_deg(), 40.0);
  EXPECT_EQ(report.yaw_blend_deg, 40.0);
  EXPECT_NE(soft.regressor_summary().find("blend 40"), std::string::npos);
  int below = 0, between = 0;
  for (const PoseSample& s : x.test) {
    const double c = x.coarse.predict(s.features, s.depth_m, s.measured_share).angles_deg[0];
    const double y = soft.predict(s.features, s.depth_m, s.measured_share).angles_deg[0];
    if (std::abs(c) < 20) {
      EXPECT_EQ(c, y);
      ++below;
    } else if (std::abs(c) > 25 && std::abs(c) < 35) {
      EXPECT_NE(c, y) << "the hard blend (T -+ 5) would leave this coarse yaw alone";
      ++between;
    }
  }
  EXPECT_GT(below, 5);
  EXPECT_GT(between, 2);
  const fs::path p = temp_dir() / "soft.yml";
  soft.write(p);
  const PoseModel r = PoseModel::read(p);
  EXPECT_EQ(r.yaw_blend_deg(), 40.0);
  expect_same_predictions(soft, r, x.test);
  fs::remove_all(p.parent_path());
  o.yaw_blend_grid = {0.5};
  EXPECT_THROW(PoseModel::train(x.train, x.calibration, o), OptionError);
  o.yaw_blend_grid = {};
  EXPECT_THROW(PoseModel::train(x.train, x.calibration, o), OptionError);
}

TEST(PoseModel, MalformedYawExpertFilesAreRejectedNamingTheFile) {
  const PoseModel& m = expert_pair().fine;
  ASSERT_GT(m.yaw_takeover_deg(), 0);
  const fs::path dir = temp_dir();
  const fs::path good = dir / "good.yml";
  m.write(good);
  const std::string text = read_text(good);
  const auto expect_rejected = [&](const std::string& name, const std::string& content,
                                   const std::string& says) {
    const fs::path p = dir / name;
    write_text(p, content);
    try {
      PoseModel::read(p);
      ADD_FAILURE() << name << " was accepted";
    } catch (const FileError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
      EXPECT_NE(msg.find(says), std::string::npos) << name << ": " << msg;
    }
  };
  const auto replaced = [&](const std::string& from, const std::string& to, size_t start = 0) {
    std::string s = text;
    const size_t at = s.find(from, start);
    EXPECT_NE(at, std::string::npos) << from;
    return s.replace(at, from.size(), to);
  };
  const size_t experts = text.find("krr_yaw_experts:");
  ASSERT_NE(experts, std::string::npos);
  expect_rejected("takeover.yml", replaced("yaw_takeover_deg: ", "yaw_takeover_deg: 1"),
                  "yaw_takeover_deg");
  expect_rejected("negative.yml", replaced("yaw_takeover_deg: ", "yaw_takeover_deg: -"),
                  "yaw_takeover_deg");
  expect_rejected("noexperts.yml", replaced("krr_yaw_experts:", "krr_yaw_expert:"),
                  "krr_yaw_experts");
  expect_rejected("noblend.yml", replaced("yaw_blend_deg:", "yaw_blend:"), "yaw_blend_deg");
  expect_rejected("blend0.yml", replaced("yaw_blend_deg: ", "yaw_blend_deg: -"), "yaw_blend_deg");
  expect_rejected("blend.yml", replaced("yaw_blend_deg: ", "yaw_blend_deg: 9"), "yaw_blend_deg");
  // The same numbers as (m + 1) * 2 x 1: OpenCV reads it, the shape is wrong.
  const size_t rows_at = text.find("rows: ", experts) + 6;
  const std::string rows = text.substr(rows_at, text.find('\n', rows_at) - rows_at);
  std::string shape = text;
  shape.replace(shape.find("cols: 2", experts), 7, "cols: 1");
  shape.replace(rows_at, rows.size(), std::to_string(2 * std::stoi(rows)));
  expect_rejected("shape.yml", shape, "krr_yaw_experts");
  std::string nan_text = text;
  const size_t data = nan_text.find("data: [ ", experts) + 8;
  nan_text.replace(data, nan_text.find(',', data) - data, ".nan");
  expect_rejected("nan.yml", nan_text, "non-finite");
  fs::remove_all(dir);
}

// The vectorised basis row against the plain loop: the same up to float rounding, for k with and
// without a tail of the eight lanes.
TEST(PoseModel, VectorisedKernelRowMatchesTheReference) {
  std::mt19937 rng(5);
  std::normal_distribution<float> g(0.f, 1.f);
  for (const int k : {64, 13, 3}) {
    cv::Mat centres(50, k, CV_32F), x(1, k, CV_32F);
    for (int j = 0; j < centres.rows; ++j) {
      for (int i = 0; i < k; ++i) centres.at<float>(j, i) = g(rng);
    }
    for (int i = 0; i < k; ++i) x.at<float>(i) = g(rng);
    centres.row(7).copyTo(x);  // one centre at distance 0: exactly 1
    std::vector<double> fast(50), ref(50);
    pose_rbf_row(x.ptr<float>(0), centres, 1.0 / k, fast.data());
    pose_rbf_row_reference(x.ptr<float>(0), centres, 1.0 / k, ref.data());
    for (size_t j = 0; j < fast.size(); ++j) {
      EXPECT_NEAR(fast[j], ref[j], 1e-6 * std::max(ref[j], 1e-3)) << k << " " << j;
      EXPECT_GT(ref[j], 0.0);
    }
    EXPECT_EQ(fast[7], 1.0);
  }
}

// Synthetic samples whose features also move with a window offset (x, y up to +-3 cm), as a
// shifted window's HOG does: the alignment's mechanics without rendering.
std::vector<PoseSample> offset_samples(int n, unsigned seed) {
  std::vector<PoseSample> out = synthetic_samples(n, seed);
  std::mt19937 rng(seed + 100);
  std::normal_distribution<double> off(0, 0.015);
  for (PoseSample& s : out) {
    s.window_offset_m = {off(rng), off(rng), 0.0};
    for (int j = 0; j < 24; ++j) {
      s.features.at<float>(j) =
          static_cast<float>(std::sin(s.window_offset_m[j % 2] * (40.0 + 5 * j) + 0.2 * j));
    }
  }
  return out;
}

// Window alignment: two more weight vectors predict the window offset (much better than 0 on
// unseen samples); the angles are those of the model without it; the file keeps them.
TEST(PoseModel, WindowAlignmentPredictsTheOffsetAndReadsBack) {
  const std::vector<PoseSample> train = offset_samples(300, 11), cal = offset_samples(100, 12),
                                test = offset_samples(100, 13);
  PoseTrainOptions o;
  o.regressor = PoseRegressor::kKernelRidge;
  o.pca_components = 16;
  o.centres = 80;
  o.gamma_factors = {0.25, 0.5};
  o.ridge_grid = {1e-3, 1e-2};
  const PoseModel plain = PoseModel::train(train, cal, o);
  EXPECT_FALSE(plain.aligns());
  o.window_alignment = true;
  PoseTrainReport report;
  const PoseModel m = PoseModel::train(train, cal, o, &report);
  ASSERT_TRUE(m.aligns());
  EXPECT_NE(m.regressor_summary().find("window alignment"), std::string::npos);
  EXPECT_LT(report.offset_aligned_mm, 0.7 * report.offset_given_mm);
  double given = 0, left = 0;
  for (const PoseSample& s : test) {
    const PoseEstimate a = plain.predict(s.features, s.depth_m, s.measured_share);
    const PoseEstimate b = m.predict(s.features, s.depth_m, s.measured_share);
    for (int k = 0; k < 3; ++k) EXPECT_EQ(a.angles_deg[k], b.angles_deg[k]);
    EXPECT_EQ(a.window_offset_m, cv::Vec2d(0, 0));
    given += std::hypot(s.window_offset_m[0], s.window_offset_m[1]);
    left += std::hypot(s.window_offset_m[0] - b.window_offset_m[0],
                       s.window_offset_m[1] - b.window_offset_m[1]);
  }
  EXPECT_LT(left, 0.7 * given);
  const fs::path dir = temp_dir();
  const fs::path p = dir / "aligned.yml";
  m.write(p);
  const PoseModel r = PoseModel::read(p);
  EXPECT_TRUE(r.aligns());
  expect_same_predictions(m, r, test);
  // Malformed: the offset weights of the wrong shape or not finite.
  const std::string text = read_text(p);
  const size_t at = text.find("krr_window_offset:");
  ASSERT_NE(at, std::string::npos);
  std::string shape = text;
  shape.replace(shape.find("cols: 2", at), 7, "cols: 1");
  const size_t rows_at = shape.find("rows: ", at) + 6;
  const std::string rows = shape.substr(rows_at, shape.find('\n', rows_at) - rows_at);
  shape.replace(rows_at, rows.size(), std::to_string(2 * std::stoi(rows)));
  std::string nan_text = text;
  const size_t data = nan_text.find("data: [ ", at) + 8;
  nan_text.replace(data, nan_text.find(',', data) - data, ".nan");
  for (const auto& [name, content] :
       {std::pair<std::string, std::string>{"shape.yml", shape}, {"nan.yml", nan_text}}) {
    write_text(dir / name, content);
    try {
      PoseModel::read(dir / name);
      ADD_FAILURE() << name << " accepted";
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find("krr_window_offset"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  }
  fs::remove_all(dir);
  o.regressor = PoseRegressor::kSvr;
  EXPECT_THROW(PoseModel::train(train, cal, o), OptionError);
}

// Jittered copies train the regressors only: the standardisation and the PCA (hence the
// residual of the confidence) are those of the other samples, while the regressors change.
TEST(PoseModel, JitteredCopiesDoNotChangeTheProjection) {
  const ExpertPair& x = expert_pair();
  std::vector<PoseSample> with = x.train;
  std::vector<PoseSample> extra = synthetic_samples(200, 4);
  for (PoseSample& s : extra) {
    s.features = s.features * 3 + 1;  // far from the others: it would move the PCA
    s.jittered = true;
  }
  with.insert(with.end(), extra.begin(), extra.end());
  PoseTrainOptions o;
  o.regressor = PoseRegressor::kKernelRidge;
  o.pca_components = 16;
  o.centres = 60;
  o.gamma_factors = {0.5};
  o.ridge_grid = {1e-2};
  const PoseModel a = PoseModel::train(x.train, x.calibration, o);
  const PoseModel b = PoseModel::train(with, x.calibration, o);
  const fs::path dir = temp_dir();
  a.write(dir / "a.yml");
  b.write(dir / "b.yml");
  const auto block = [](const std::string& text) {
    const size_t from = text.find("feature_mean:"), to = text.find("target_scale_deg:");
    EXPECT_NE(from, std::string::npos);
    EXPECT_NE(to, std::string::npos);
    return text.substr(from, to - from);
  };
  EXPECT_EQ(block(read_text(dir / "a.yml")), block(read_text(dir / "b.yml")));
  const PoseEstimate pa = a.predict(x.test[0].features, 1.5, 0.8);
  const PoseEstimate pb = b.predict(x.test[0].features, 1.5, 0.8);
  EXPECT_NE(pa.angles_deg[0], pb.angles_deg[0]);
  for (PoseSample& s : with) s.jittered = true;
  EXPECT_THROW(PoseModel::train(with, x.calibration, o), Error);
  fs::remove_all(dir);
}

TEST(PoseModel, TrainingRejectsYawExpertsWithoutKernelRidge) {
  const ExpertPair& t = expert_pair();
  PoseTrainOptions o;
  o.yaw_experts = true;  // with the default SVR
  EXPECT_THROW(PoseModel::train(t.train, t.calibration, o), OptionError);
  o.regressor = PoseRegressor::kKernelRidge;
  o.yaw_takeover_grid = {90.0};
  EXPECT_THROW(PoseModel::train(t.train, t.calibration, o), OptionError);
  o.yaw_takeover_grid = {};
  EXPECT_THROW(PoseModel::train(t.train, t.calibration, o), OptionError);
  o.yaw_takeover_grid = {40.0};
  o.yaw_expert_split_deg = 85.0;
  EXPECT_THROW(PoseModel::train(t.train, t.calibration, o), OptionError);
}

TEST(PoseModel, FileKeepsTheDescription) {
  const Tiny& t = small_model();
  const fs::path p = temp_dir() / "model.yml";
  PoseModel m = t.model;
  m.description = "tiny test model";
  m.write(p);
  const PoseModel r = PoseModel::read(p);
  EXPECT_EQ(r.description, "tiny test model");
  EXPECT_EQ(r.components(), m.components());
  EXPECT_TRUE(r.feature_options() == m.feature_options());
  expect_same_predictions(m, r, t.test);
  fs::remove_all(p.parent_path());
}

TEST(PoseModel, MalformedFilesAreRejectedNamingTheFile) {
  const Tiny& t = small_model();
  const fs::path dir = temp_dir();
  const fs::path good = dir / "good.yml";
  t.model.write(good);
  const std::string text = read_text(good);
  const auto expect_rejected = [&](const std::string& name, const std::string& content,
                                   const std::string& says) {
    const fs::path p = dir / name;
    write_text(p, content);
    try {
      PoseModel::read(p);
      ADD_FAILURE() << name << " was accepted";
    } catch (const FileError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
      EXPECT_NE(msg.find(says), std::string::npos) << name << ": " << msg;
    }
  };
  const auto replaced = [&](const std::string& from, const std::string& to) {
    std::string s = text;
    const size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return s.replace(at, from.size(), to);
  };
  expect_rejected("missing.yml", "", "");
  fs::remove(dir / "missing.yml");
  try {
    PoseModel::read(dir / "missing.yml");
    ADD_FAILURE();
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("missing.yml"), std::string::npos);
  }
  expect_rejected("garbage.yml", "this is : not [ a model", "");
  expect_rejected("format.yml", replaced("headloc-pose-model", "headloc-skin-model"),
                  "format 'headloc-skin-model'");
  expect_rejected("version.yml", replaced("version: 7", "version: 8"), "version 8");
  expect_rejected("version0.yml", replaced("version: 7", "version: 0"), "version 0");
  {
    const size_t at = text.find("unfamiliar_kernel:");
    ASSERT_NE(at, std::string::npos);
    const size_t end = text.find('\n', at) + 1;
    std::string none = text, high = text, negative = text;
    none.erase(at, end - at);
    high.replace(at, end - at, "unfamiliar_kernel: 1.5\n");
    negative.replace(at, end - at, "unfamiliar_kernel: -0.1\n");
    expect_rejected("unfamiliar_none.yml", none, "unfamiliar_kernel");
    expect_rejected("unfamiliar_high.yml", high, "unfamiliar_kernel");
    expect_rejected("unfamiliar_negative.yml", negative, "unfamiliar_kernel");
  }
  expect_rejected("symmetry.yml", replaced("symmetry: 0", "symmetry: 1"), "features.symmetry");
  expect_rejected("regressor.yml", replaced("regressor: svr", "regressor: tree"),
                  "regressor 'tree'");
  expect_rejected("truncated.yml", text.substr(0, text.size() / 2), "");
  expect_rejected("grid.yml", replaced("grid: 12", "grid: 10"), "must be a 1 x 64");
  expect_rejected("nosvm.yml", replaced("svm_roll:", "svm_rolls:"), "svm_roll");
  expect_rejected("border.yml", replaced("border: 1", "border: 9"), "features.border");
  fs::remove_all(dir);
}

TEST(PoseModel, MalformedKernelRidgeFilesAreRejectedNamingTheFile) {
  const Tiny& t = small_model(PoseRegressor::kKernelRidge);
  const fs::path dir = temp_dir();
  const fs::path good = dir / "good.yml";
  t.model.write(good);
  const std::string text = read_text(good);
  const auto expect_rejected = [&](const std::string& name, const std::string& from,
                                   const std::string& to, const std::string& says) {
    std::string s = text;
    const size_t at = s.find(from);
    ASSERT_NE(at, std::string::npos) << from;
    const fs::path p = dir / name;
    write_text(p, s.replace(at, from.size(), to));
    try {
      PoseModel::read(p);
      ADD_FAILURE() << name << " was accepted";
    } catch (const FileError& e) {
      const std::string msg = e.what();
      EXPECT_NE(msg.find(p.string()), std::string::npos) << msg;
      EXPECT_NE(msg.find(says), std::string::npos) << name << ": " << msg;
    }
  };
  expect_rejected("gamma.yml", "krr_gamma: ", "krr_gamma: -", "krr_gamma");
  expect_rejected("centres.yml", "krr_centres:", "krr_centers:", "krr_centres");
  expect_rejected("weights.yml", "krr_weights:", "krr_weight:", "krr_weights");
  expect_rejected("rows.yml", "rows: 11", "rows: 12", "");
  // The first weight made non-finite.
  std::string nan_text = text;
  const size_t data = nan_text.find("data: [ ", nan_text.find("krr_weights:")) + 8;
  nan_text.replace(data, nan_text.find(',', data) - data, ".nan");
  write_text(dir / "nan.yml", nan_text);
  try {
    PoseModel::read(dir / "nan.yml");
    ADD_FAILURE() << "nan.yml was accepted";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("non-finite"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

TEST(PoseModel, TrainingRejectsBadInput) {
  const Tiny& t = small_model();
  PoseTrainOptions o;
  EXPECT_THROW(PoseModel::train({}, t.calibration, o), Error);
  std::vector<PoseSample> bad = t.train;
  bad[3].features = cv::Mat::zeros(1, 7, CV_32F);
  try {
    PoseModel::train(bad, t.calibration, o);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("training sample 3 has 7 features"), std::string::npos)
        << e.what();
  }
  o.pca_components = 1000;
  EXPECT_THROW(PoseModel::train(t.train, t.calibration, o), OptionError);
}

// The shipped model on held-back faces (data/heads identities 2 and 3 are never in its
// training), through the sensor effects and the SAD stereo, at 0.9-1.3 m, over the full angle
// ranges: far better than the best constant (0, the middle of the symmetric ranges). The bounds
// (docs/pose.md: the model's yaw and pitch errors are about 0.4 of the constant's at 1 m) fail
// for a constant predictor and for a model that no longer sees the face.
TEST(PoseEstimator, ShippedModelBeatsAConstantOnHeldBackFacesNear1m) {
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  PoseDataOptions o;
  o.scene.min_depth_m = 0.9;
  o.scene.max_depth_m = 1.3;
  o.base_identities = {2, 3};
  o.first_person = 5000;
  o.people = 3;
  o.views_per_person = 8;
  o.seed = 11;
  const auto samples =
      make_pose_data(bundled_heads(), workcell_textures(), o, {model.feature_options()}).samples[0];
  ASSERT_GE(samples.size(), 20u);
  cv::Vec3d model_err(0, 0, 0), constant_err(0, 0, 0);
  for (const PoseSample& s : samples) {
    const PoseEstimate e = model.predict(s.features, s.depth_m, s.measured_share);
    for (int a = 0; a < 3; ++a) {
      model_err[a] += std::abs(e.angles_deg[a] - s.angles_deg[a]);
      constant_err[a] += std::abs(s.angles_deg[a]);
    }
  }
  const double n = static_cast<double>(samples.size());
  model_err /= n;
  constant_err /= n;
  EXPECT_LT(model_err[0], 0.6 * constant_err[0])
      << "yaw: model " << model_err[0] << " deg, constant " << constant_err[0] << " deg";
  EXPECT_LT(model_err[1], 0.7 * constant_err[1])
      << "pitch: model " << model_err[1] << " deg, constant " << constant_err[1] << " deg";
  EXPECT_LT(model_err[2], 0.9 * constant_err[2])
      << "roll: model " << model_err[2] << " deg, constant " << constant_err[2] << " deg";
  std::cout << "shipped model at 0.9-1.3 m, " << samples.size() << " held-back views: |error| yaw "
            << model_err[0] << " pitch " << model_err[1] << " roll " << model_err[2]
            << " deg (constant " << constant_err[0] << ", " << constant_err[1] << ", "
            << constant_err[2] << ")\n";
}

// The shipped model aligns its window: on held-back views at 1-2.5 m with a 2 cm centre error
// the estimator's moved window is nearer the true head centre (x, y) than the given one; with
// align off it looks once.
TEST(PoseEstimator, ShippedModelMovesTheWindowTowardsTheHeadCentre) {
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  ASSERT_TRUE(model.aligns()) << model.regressor_summary();
  PoseSceneOptions so;
  so.min_depth_m = 1.0;
  so.max_depth_m = 2.5;
  double given = 0, moved = 0;
  int n = 0;
  for (int v = 0; v < 16; ++v) {
    PoseView view =
        render_pose_view(bundled_heads(), {2, 3}, 6000 + v / 4, v % 4, 13, workcell_textures(), so);
    // A 2 cm error of the locator, alternately left, right, up and down.
    const double e = 0.02;
    const cv::Vec3d err[4] = {{e, 0, 0}, {-e, 0, 0}, {0, e, 0}, {0, -e, 0}};
    view.center_given = view.center_true + err[v % 4];
    DisparityEngine engine(LocatePipelineOptions::workcell_defaults().disparity);
    const DisparityResult dr = engine.compute(view.scene.left, view.scene.right);
    const PoseEstimator est(model, PoseCamera::from_rig(view.scene.rig));
    const auto a = est.estimate(dr.disparity, dr.valid, view.scene.left, view.center_given);
    if (!a) continue;
    EXPECT_TRUE(a->aligned);
    ++n;
    const cv::Vec3d off = view.center_given - view.center_true;
    given += std::hypot(off[0], off[1]);
    moved += std::hypot(off[0] - a->window_offset_m[0], off[1] - a->window_offset_m[1]);
    PoseEstimatorOptions no;
    no.align = false;
    const auto b = PoseEstimator(model, PoseCamera::from_rig(view.scene.rig), no)
                       .estimate(dr.disparity, dr.valid, view.scene.left, view.center_given);
    ASSERT_TRUE(b);
    EXPECT_FALSE(b->aligned);
  }
  ASSERT_GE(n, 12);
  EXPECT_LT(moved, 0.8 * given) << "mean |x, y offset| " << given / n * 1000 << " mm given, "
                                << moved / n * 1000 << " mm after the move";
  std::cout << "shipped model, " << n << " held-back views with a 2 cm centre error: |x, y offset| "
            << given / n * 1000 << " mm given, " << moved / n * 1000 << " mm after the move\n";
}

// The iterated alignment (PoseEstimatorOptions::alignment_steps, docs/pose.md "Sixth pass") on
// rendered held-back views with a 2 cm centre error: 1 step is the fourth pass's estimator to the
// bit (written out here: the offset of the given window, one move clamped to max_alignment_m, the
// look there); 2 steps move again by the offset that look predicts and answer differently; the
// mean of the moved windows' angles is the mean of those two looks; a stop threshold above every
// predicted offset leaves 1 step. Bad options are rejected.
TEST(PoseEstimator, IteratedAlignmentStepsAgainAndOneStepIsTheFourthPassToTheBit) {
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  ASSERT_TRUE(model.aligns());
  PoseSceneOptions so;
  so.min_depth_m = 1.0;
  so.max_depth_m = 2.5;
  int n = 0, changed = 0;
  for (int v = 0; v < 8; ++v) {
    PoseView view =
        render_pose_view(bundled_heads(), {2, 3}, 6100 + v / 4, v % 4, 19, workcell_textures(), so);
    const double d = 0.02;
    const cv::Vec3d err[4] = {{d, 0, 0}, {-d, 0, 0}, {0, d, 0}, {0, -d, 0}};
    view.center_given = view.center_true + err[v % 4];
    DisparityEngine engine(LocatePipelineOptions::workcell_defaults().disparity);
    const DisparityResult dr = engine.compute(view.scene.left, view.scene.right);
    const PoseCamera cam = PoseCamera::from_rig(view.scene.rig);
    const cv::Mat& left = view.scene.left;
    const cv::Vec3d c = view.center_given;
    PoseEstimatorOptions one, two, two_mean, stop, mirrored;
    one.mirror_average = two.mirror_average = two_mean.mirror_average = stop.mirror_average = false;
    two.alignment_steps = two_mean.alignment_steps = 2;
    two_mean.average_aligned = true;
    stop.alignment_steps = 3;
    stop.alignment_stop_m = 0.05;
    const auto e1 = PoseEstimator(model, cam, one).estimate(dr.disparity, dr.valid, left, c);
    if (!e1) continue;
    ASSERT_TRUE(e1->aligned);
    ++n;
    // The fourth pass's two looks, written out.
    const auto f = extract_pose_features(dr.disparity, dr.valid, left, cam, c,
                                         model.feature_options(), model.uses_depth_cells());
    ASSERT_TRUE(f);
    const cv::Vec2d off = model.predict_window_offset(f->values);
    const double lim = one.max_alignment_m;
    const cv::Vec3d moved(c[0] - std::clamp(off[0], -lim, lim),
                          c[1] - std::clamp(off[1], -lim, lim), c[2]);
    const auto g =
        extract_pose_features(dr.disparity, dr.valid, left, cam, moved, model.feature_options());
    ASSERT_TRUE(g);
    const PoseEstimate before = model.predict(g->values, g->reference_depth_m, g->measured_share);
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(e1->angles_deg[k], before.angles_deg[k]) << v << " angle " << k;
      EXPECT_EQ(e1->sigma_deg[k], before.sigma_deg[k]) << v << " angle " << k;
      EXPECT_EQ(e1->confidence[k], before.confidence[k]) << v << " angle " << k;
    }
    EXPECT_EQ(e1->window_offset_m, off);
    EXPECT_EQ(e1->alignment_looks, 1);
    // The default estimator (the mirror mean): the same move, the moved window's look with its
    // mirror image.
    ASSERT_TRUE(mirrored.mirror_average);
    const auto em = PoseEstimator(model, cam, mirrored).estimate(dr.disparity, dr.valid, left, c);
    ASSERT_TRUE(em);
    const PoseEstimate both =
        model.predict(g->values, g->reference_depth_m, g->measured_share, PoseKernels::kFast, true);
    EXPECT_EQ(em->angles_deg, both.angles_deg) << v;
    EXPECT_EQ(em->window_offset_m, off) << v;
    // Two steps: the window moved again by the offset the first moved look predicts.
    const auto e2 = PoseEstimator(model, cam, two).estimate(dr.disparity, dr.valid, left, c);
    ASSERT_TRUE(e2);
    EXPECT_EQ(e2->alignment_looks, 2);
    const cv::Vec2d second(std::clamp(off[0], -lim, lim) + before.window_offset_m[0],
                           std::clamp(off[1], -lim, lim) + before.window_offset_m[1]);
    EXPECT_EQ(e2->window_offset_m, second);
    changed += e2->angles_deg != e1->angles_deg ? 1 : 0;
    const auto m2 = PoseEstimator(model, cam, two_mean).estimate(dr.disparity, dr.valid, left, c);
    ASSERT_TRUE(m2);
    EXPECT_EQ(m2->angles_deg, (e1->angles_deg + e2->angles_deg) * 0.5);
    EXPECT_EQ(m2->sigma_deg, e2->sigma_deg);
    // A stop threshold of 5 cm: no second move unless the first moved look predicts more.
    const auto s3 = PoseEstimator(model, cam, stop).estimate(dr.disparity, dr.valid, left, c);
    ASSERT_TRUE(s3);
    if (std::abs(before.window_offset_m[0]) < 0.05 && std::abs(before.window_offset_m[1]) < 0.05) {
      EXPECT_EQ(s3->alignment_looks, 1);
      EXPECT_EQ(s3->angles_deg, e1->angles_deg);
    }
  }
  ASSERT_GE(n, 6);
  EXPECT_GE(changed, n - 1) << "2 steps changed the angles of " << changed << " of " << n;
  PoseEstimatorOptions bad;
  bad.alignment_steps = 0;
  EXPECT_THROW(bad.validate(), OptionError);
  bad.alignment_steps = 4;
  EXPECT_THROW(bad.validate(), OptionError);
  bad.alignment_steps = 2;
  bad.alignment_stop_m = -0.001;
  EXPECT_THROW(bad.validate(), OptionError);
  bad.alignment_stop_m = 0.06;
  EXPECT_THROW(bad.validate(), OptionError);
}

// The fast kernels (pose_kernels.h) answer as the references do with the shipped model on
// rendered held-back views at 0.7-4 m, each at 9 given centres (the view's and 8 more shifted by
// up to 1.5 cm: windows at other sub-pixel positions and sizes): the features of the first look
// to the bit, and every field of the estimate to the bit for the kernel ridge and SVR models; a
// network model's forward pass (pose_net.h) sums in another order than its reference, so its
// offsets agree within float rounding (1 um); the moved window then lies a rounding apart, which
// can change a grey level by one, so its angles agree within 0.1 deg (the largest difference
// seen: 0.026 deg) and its sigma within 1e-3 relative.
TEST(PoseEstimator, FastKernelsGiveTheShippedModelsAnswers) {
  const PoseModel model = PoseModel::read(kModels / "pose_default.yml.gz");
  const bool exact = model.regressor() != PoseRegressor::kCnn;
  const auto same = [&](double x, double y, double tolerance) {
    return exact ? x == y : std::abs(x - y) <= tolerance;
  };
  PoseSceneOptions so;
  int compared = 0, aligned = 0;
  for (int v = 0; v < 16; ++v) {
    so.min_depth_m = 0.7 + 0.2 * v;
    so.max_depth_m = so.min_depth_m + 0.2;
    const PoseView view =
        render_pose_view(bundled_heads(), {2, 3}, 7000 + v, 0, 17, workcell_textures(), so);
    DisparityEngine engine(LocatePipelineOptions::workcell_defaults().disparity);
    const DisparityResult dr = engine.compute(view.scene.left, view.scene.right);
    const PoseCamera cam = PoseCamera::from_rig(view.scene.rig);
    PoseEstimatorOptions ref_options;
    ref_options.kernels = PoseKernels::kReference;
    const PoseEstimator fast(model, cam), ref(model, cam, ref_options);
    for (int s = 0; s < 9; ++s) {
      const int sx = s % 3 - 1, sy = s / 3 - 1, sz = s % 2;  // a 3 x 3 grid, every other deeper
      const cv::Vec3d shift(0.0075 * sx, 0.0075 * sy, 0.01 * sz);
      const cv::Vec3d c = view.center_given + shift * (1 + s % 2);
      const auto ff = extract_pose_features(dr.disparity, dr.valid, view.scene.left, cam, c,
                                            model.feature_options(), true, PoseKernels::kFast);
      const auto fr = extract_pose_features(dr.disparity, dr.valid, view.scene.left, cam, c,
                                            model.feature_options(), true, PoseKernels::kReference);
      ASSERT_EQ(ff.has_value(), fr.has_value());
      if (ff) {
        ASSERT_EQ(cv::norm(ff->values, fr->values, cv::NORM_INF), 0.0) << v << " " << s;
        EXPECT_EQ(ff->measured_share, fr->measured_share);
        EXPECT_EQ(ff->reference_depth_m, fr->reference_depth_m);
      }
      const auto a = fast.estimate(dr.disparity, dr.valid, view.scene.left, c);
      const auto b = ref.estimate(dr.disparity, dr.valid, view.scene.left, c);
      ASSERT_EQ(a.has_value(), b.has_value()) << v << " " << s;
      if (!a) continue;
      ++compared;
      aligned += a->aligned ? 1 : 0;
      EXPECT_EQ(a->aligned, b->aligned);
      for (int k = 0; k < 3; ++k) {
        EXPECT_TRUE(same(a->angles_deg[k], b->angles_deg[k], 0.1))
            << v << " " << s << " angle " << k << ": " << a->angles_deg[k] << " "
            << b->angles_deg[k];
        EXPECT_TRUE(same(a->sigma_deg[k], b->sigma_deg[k], 1e-3 * b->sigma_deg[k]))
            << v << " " << s << " angle " << k;
        EXPECT_TRUE(same(a->confidence[k], b->confidence[k], 1e-3))
            << v << " " << s << " angle " << k;
      }
      EXPECT_TRUE(same(a->window_offset_m[0], b->window_offset_m[0], 1e-6));
      EXPECT_TRUE(same(a->window_offset_m[1], b->window_offset_m[1], 1e-6));
      EXPECT_TRUE(same(a->depth_m, b->depth_m, 1e-9));
      EXPECT_TRUE(same(a->measured_share, b->measured_share, 1e-9));
    }
  }
  EXPECT_GE(compared, 100);
  EXPECT_GE(aligned, 80);
  std::cout << compared << " estimates (" << aligned << " from the moved window) the same with "
            << "the fast and the reference kernels" << (exact ? "" : " (within float rounding)")
            << "\n";
}

// The shipped model's confidence (fitted on its calibration persons) falls for a poorly measured
// head and for a window unlike the training faces (a flat grey image: a large PCA residual). Its
// errors do not grow with distance on the calibration persons (docs/pose.md), so the depth term
// is not tested here.
TEST(PoseEstimator, ShippedModelIsLessConfidentAboutPoorlyMeasuredAndUnfamiliarHeads) {
  const fs::path shipped = kModels / "pose_default.yml.gz";
  ASSERT_TRUE(fs::exists(shipped));
  const PoseModel model = PoseModel::read(shipped);
  PoseSceneOptions so;
  so.min_depth_m = so.max_depth_m = 1.2;
  const PoseView v = render_pose_view(bundled_heads(), {2, 3}, 4000, 0, 9, workcell_textures(), so);
  const PoseCamera cam = PoseCamera::from_rig(v.scene.rig);
  const auto f = extract_pose_features(v.scene.disparity, {}, v.scene.left, cam, v.center_true,
                                       model.feature_options());
  const cv::Mat grey(v.scene.left.size(), CV_8UC3, cv::Scalar(128, 128, 128));
  const auto flat = extract_pose_features(v.scene.disparity, {}, grey, cam, v.center_true,
                                          model.feature_options());
  ASSERT_TRUE(f && flat);
  const PoseEstimate face = model.predict(f->values, 1.2, 0.9);
  const PoseEstimate sparse = model.predict(f->values, 1.2, 0.3);
  const PoseEstimate unfamiliar = model.predict(flat->values, 1.2, 0.9);
  for (int a = 0; a < 3; ++a) {
    EXPECT_GT(sparse.sigma_deg[a], face.sigma_deg[a]) << a;
    EXPECT_GT(unfamiliar.sigma_deg[a], face.sigma_deg[a]) << a;
  }
  EXPECT_LT(sparse.min_confidence(), face.min_confidence());
  EXPECT_LT(unfamiliar.min_confidence(), face.min_confidence());
}

TEST(PoseEstimator, EstimatesFromImagesAndSaysNothingWithoutDepth) {
  const Tiny& t = small_model();
  PoseSceneOptions so;
  so.min_depth_m = 1.0;
  so.max_depth_m = 1.4;
  const PoseView v = render_pose_view(bundled_heads(), {2, 3}, 3000, 0, 5, workcell_textures(), so);
  const PoseCamera cam = PoseCamera::from_rig(v.scene.rig);
  const PoseEstimator est(t.model, cam);
  // The true disparity (every pixel measured) of the rendered view.
  const auto e = est.estimate(v.scene.disparity, {}, v.scene.left, v.center_true);
  ASSERT_TRUE(e);
  EXPECT_GT(e->measured_share, 0.5);
  EXPECT_GT(e->ms, 0.0);
  const cv::Mat none(v.scene.disparity.size(), CV_32F,
                     cv::Scalar(std::numeric_limits<double>::infinity()));
  EXPECT_FALSE(est.estimate(none, {}, v.scene.left, v.center_true));
}

}  // namespace
}  // namespace headloc

namespace headloc {
namespace {

// The floor of the nearest centre's kernel (file version 5): the calibration faces are at or
// above it; a window under it gets the largest sigma in every angle, its angles unchanged (the
// shipped model's flat grey window:
// ShippedModelIsLessConfidentAboutPoorlyMeasuredAndUnfamiliarHeads). Version 4 files have no floor.
TEST(PoseModel, AWindowUnlikeEveryCalibrationFaceGetsTheLargestSigma) {
  const Tiny& t = small_model(PoseRegressor::kKernelRidge);
  const double floor = t.model.unfamiliar_kernel();
  ASSERT_GT(floor, 0.0);
  ASSERT_LT(floor, 1.0);
  const PoseSample* ordinary = nullptr;  // a calibration sample that is not a centre
  for (const PoseSample& s : t.calibration) {
    const double k = t.model.nearest_centre_kernel(s.features);
    EXPECT_GE(k, floor * (1 - 1e-4));
    if (k < 0.99 && ordinary == nullptr) ordinary = &s;
  }
  ASSERT_NE(ordinary, nullptr);
  const PoseEstimate e =
      t.model.predict(ordinary->features, ordinary->depth_m, ordinary->measured_share);
  const fs::path p = temp_dir() / "floor.yml";
  t.model.write(p);
  const std::string text = read_text(p);
  const size_t at = text.find("unfamiliar_kernel:");
  ASSERT_NE(at, std::string::npos);
  const size_t end = text.find('\n', at) + 1;
  std::string raised = text;
  raised.replace(at, end - at, "unfamiliar_kernel: 0.995\n");
  write_text(p, raised);
  const PoseModel strict = PoseModel::read(p);
  const PoseEstimate es =
      strict.predict(ordinary->features, ordinary->depth_m, ordinary->measured_share);
  std::string v4_text = text;
  v4_text.erase(at, end - at);
  v4_text.replace(v4_text.find("version: 7"), 10, "version: 4");
  write_text(p, v4_text);
  const PoseModel v4 = PoseModel::read(p);
  EXPECT_EQ(v4.unfamiliar_kernel(), 0.0);
  const PoseEstimate e4 =
      v4.predict(ordinary->features, ordinary->depth_m, ordinary->measured_share);
  for (int a = 0; a < 3; ++a) {
    EXPECT_LT(e.sigma_deg[a], 180.0) << a;
    EXPECT_EQ(es.sigma_deg[a], 180.0) << a;  // under the raised floor
    EXPECT_LT(es.confidence[a], 0.05) << a;
    EXPECT_EQ(es.angles_deg[a], e.angles_deg[a]) << a;
    EXPECT_EQ(e4.sigma_deg[a], e.sigma_deg[a]) << a;  // above the floor: no change
    EXPECT_EQ(e4.angles_deg[a], e.angles_deg[a]) << a;
  }
}

}  // namespace
}  // namespace headloc
