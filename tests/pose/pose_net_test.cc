// The pose network (pose_net.h): the fast forward pass against the plain reference, the reference
// against sums worked out by hand, the file map read back and malformed ones rejected, a pose
// model with the network regressor (file version 6) read back, and, where the build has dlib,
// the trained network converted from dlib giving dlib's own outputs (pose_net_train.h).
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "headloc/core/error.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/pose/pose_net.h"
#if HEADLOC_HAVE_DLIB
#include "headloc/pose/pose_net_train.h"
#endif

namespace headloc {
namespace {

namespace fs = std::filesystem;

// Weights drawn with He's scale (sd sqrt(2 / fan-in)), biases small: activations stay of order 1
// through every layer.
PoseNet random_net(int side, const std::vector<std::pair<int, int>>& conv,
                   const std::vector<int>& dense, unsigned seed) {
  PoseNet net(side, conv, dense);
  std::mt19937 rng(seed);
  const auto fill = [&](cv::Mat& w, cv::Mat& b) {
    std::normal_distribution<float> g(0.f, std::sqrt(2.f / static_cast<float>(w.cols)));
    for (int r = 0; r < w.rows; ++r)
      for (int c = 0; c < w.cols; ++c) w.at<float>(r, c) = g(rng);
    std::uniform_real_distribution<float> u(-0.1f, 0.1f);
    for (int c = 0; c < b.cols; ++c) b.at<float>(c) = u(rng);
  };
  for (PoseNetConv& l : net.conv()) fill(l.weights, l.bias);
  for (PoseNetDense& d : net.dense()) fill(d.weights, d.bias);
  net.prepare();
  return net;
}

std::vector<float> random_input(int side, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.f, 1.f);
  std::vector<float> in(static_cast<size_t>(side * side));
  for (float& v : in) v = g(rng);
  return in;
}

TEST(PoseNet, FastForwardAgreesWithTheReference) {
  struct Shape {
    int side;
    std::vector<std::pair<int, int>> conv;
    std::vector<int> dense;
  };
  const std::vector<Shape> shapes = {
      {32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}},  // the trained network's
      {32, {{16, 5}, {32, 3}, {64, 3}}, {128, 3}},
      {20, {{6, 3}, {10, 5}}, {7, 2}},  // filters not a multiple of 8; pools of odd sides
      {24, {{48, 3}, {16, 1}}, {9}},    // AVX-512 with 3 vectors and with 1 (24: pixel tails)
      {9, {{3, 1}}, {4}},
      {8, {}, {9, 3}},  // dense layers only
  };
  for (size_t s = 0; s < shapes.size(); ++s) {
    const Shape& sh = shapes[s];
    const PoseNet net = random_net(sh.side, sh.conv, sh.dense, 7U + static_cast<unsigned>(s));
    std::vector<float> fast(static_cast<size_t>(net.outputs())), ref(fast.size()),
        avx2(fast.size()), plain(fast.size());
    for (unsigned t = 0; t < 20; ++t) {
      const std::vector<float> in = random_input(sh.side, 100U * static_cast<unsigned>(s) + t);
      net.forward(in.data(), fast.data());
      net.forward(in.data(), avx2.data(), PoseNetSimd::kAvx2);
      net.forward(in.data(), plain.data(), PoseNetSimd::kPlain);
      net.forward_reference(in.data(), ref.data());
      for (size_t o = 0; o < ref.size(); ++o) {
        const double tol = 1e-4 * (1.0 + std::abs(static_cast<double>(ref[o])));
        ASSERT_NEAR(fast[o], ref[o], tol) << net.summary() << " input " << t << " output " << o;
        ASSERT_NEAR(plain[o], ref[o], tol) << net.summary() << " input " << t << " output " << o;
        // AVX-512 and AVX2 sum each output in the same order: the same float.
        ASSERT_EQ(fast[o], avx2[o]) << net.summary() << " input " << t << " output " << o;
      }
    }
  }
}

TEST(PoseNet, ReferenceComputesTheLayersAsDocumented) {
  // 4 x 4 input 0..15, one 3 x 3 filter that sums its neighbourhood (zero padding) minus 20,
  // ReLU, 2 x 2 max pool -> 2 x 2; dense: output 0 = 1 * pooled(0, 1) + 0.5, output 1 =
  // pooled(1, 0) - pooled(0, 0).
  PoseNet net(4, {{1, 3}}, {2});
  net.conv()[0].weights.setTo(1.0);
  net.conv()[0].bias.at<float>(0) = -20.0f;
  cv::Mat& w = net.dense()[0].weights;  // 2 x 4, inputs [row][column] of the pool's output
  w.at<float>(0, 1) = 1.0f;
  w.at<float>(1, 2) = 1.0f;
  w.at<float>(1, 0) = -1.0f;
  net.dense()[0].bias.at<float>(0) = 0.5f;
  net.prepare();
  std::vector<float> in(16);
  for (int i = 0; i < 16; ++i) in[static_cast<size_t>(i)] = static_cast<float>(i);
  // The neighbourhood sums of the 4 x 4 ramp (4 r + c), minus 20, ReLU, at each block's
  // largest: top left at (1, 1): 0+1+2+4+5+6+8+9+10 = 45 -> 25; top right at (1, 2):
  // 1+2+3+5+6+7+9+10+11 = 54 -> 34; bottom left at (2, 1): 4+5+6+8+9+10+12+13+14 = 81 -> 61.
  float out[2];
  net.forward_reference(in.data(), out);
  EXPECT_FLOAT_EQ(out[0], 34.0f + 0.5f);
  EXPECT_FLOAT_EQ(out[1], 61.0f - 25.0f);
  net.forward(in.data(), out);
  EXPECT_NEAR(out[0], 34.5f, 1e-5);
  EXPECT_NEAR(out[1], 36.0f, 1e-5);
  EXPECT_EQ(net.flat_inputs(), 4);
  EXPECT_EQ(net.multiply_adds(), 16 * 9 + 8);
  EXPECT_EQ(net.summary(), "4x4 conv3x1 fc2");
}

std::string written(const PoseNet& net) {
  cv::FileStorage fs(".yml", cv::FileStorage::WRITE | cv::FileStorage::MEMORY |
                                 cv::FileStorage::FORMAT_YAML | cv::FileStorage::BASE64);
  fs << "network"
     << "{";
  net.write(fs);
  fs << "}";
  return fs.releaseAndGetString();
}

PoseNet read_back(const std::string& text) {
  cv::FileStorage fs(text, cv::FileStorage::READ | cv::FileStorage::MEMORY);
  return PoseNet::read(fs["network"],
                       [](const std::string& what) { return FileError("memory", what); });
}

TEST(PoseNet, ReadsBackWhatItWrites) {
  const PoseNet net = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 3);
  const PoseNet back = read_back(written(net));
  EXPECT_EQ(back.summary(), net.summary());
  const std::vector<float> in = random_input(32, 9);
  float a[5], b[5];
  net.forward(in.data(), a);
  back.forward(in.data(), b);
  for (int o = 0; o < 5; ++o) EXPECT_EQ(a[o], b[o]) << o;
}

TEST(PoseNet, RejectsMalformedNetworks) {
  const PoseNet net = random_net(8, {{8, 3}}, {4, 3}, 5);
  const std::string good = written(net);
  EXPECT_NO_THROW(read_back(good));
  const auto expect_rejected = [&](const std::string& text, const std::string& says) {
    try {
      read_back(text);
      ADD_FAILURE() << "accepted: " << says;
    } catch (const FileError& e) {
      EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    }
  };
  const auto replaced = [&](const std::string& from, const std::string& to) {
    std::string t = good;
    const size_t at = t.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    if (at != std::string::npos) t.replace(at, from.size(), to);
    return t;
  };
  expect_rejected("%YAML:1.0\n---\nnetwork: 3\n", "no 'network' map");
  expect_rejected(replaced("input_side: 8", "input_side: 2"), "input side 2");
  expect_rejected(replaced("input_side: 8", "input_side: x"), "input_side");
  expect_rejected(replaced("size: 3", "size: 4"), "size must be odd");
  expect_rejected(replaced("filters: 8", "filters: 9"), "convolution 1 weights");
  expect_rejected(replaced("dense:", "dense_:"), "'network.dense'");
  expect_rejected(replaced("conv:", "conv_:"), "'network.conv'");
  // A network whose dense layer does not take the pool's output.
  PoseNet other = random_net(8, {{8, 3}}, {4, 3}, 5);
  other.dense()[0].weights = cv::Mat::zeros(4, 100, CV_32F);
  expect_rejected(written(other), "dense layer 1 weights");
  PoseNet nan_net = random_net(8, {{8, 3}}, {4, 3}, 5);
  nan_net.conv()[0].bias.at<float>(2) = std::nanf("");
  expect_rejected(written(nan_net), "non-finite");
}

// Synthetic samples for a network model: 1 x (depth cells + 32^2 pixels) features; the truth is
// what the network answers plus noise (so the offsets beat the given centre), depth 1-4 m.
std::vector<PoseSample> synthetic_samples(const PoseNet& net, const PoseFeatureOptions& fo,
                                          int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.f, 1.f);
  std::uniform_real_distribution<double> depth(1.0, 4.0), share(0.5, 1.0);
  std::vector<PoseSample> out;
  const int n = pose_feature_count(fo), pixels = fo.hog_size * fo.hog_size;
  for (int i = 0; i < count; ++i) {
    PoseSample s;
    s.features.create(1, n, CV_32F);
    for (int j = 0; j < n; ++j) s.features.at<float>(j) = g(rng);
    float o[5];
    net.forward(s.features.ptr<float>(0) + (n - pixels), o);
    for (int a = 0; a < 3; ++a) {
      s.angles_deg[a] = static_cast<double>(o[a]) * 30.0 + 2.0 * static_cast<double>(g(rng));
    }
    for (int a = 0; a < 2; ++a) {
      s.window_offset_m[a] =
          static_cast<double>(o[3 + a]) * 0.02 + 0.001 * static_cast<double>(g(rng));
    }
    s.depth_m = depth(rng);
    s.measured_share = share(rng);
    s.identity = i / 4;
    out.push_back(s);
  }
  return out;
}

PoseTrainOptions network_options(const PoseNet& net) {
  PoseTrainOptions o;
  o.features.intensity = true;
  o.features.pixels = true;
  o.features.hog_size = 32;
  o.regressor = PoseRegressor::kCnn;
  o.depth_weight = 0.0;
  o.pca_components = 16;
  o.network = &net;
  return o;
}

// A model file's text.
std::string file_text(const fs::path& path) {
  std::ifstream in(path);
  return {std::istreambuf_iterator<char>(in), {}};
}

// The model text with its first `from` replaced by `to`, written to `name` in the test's temporary
// folder, must be refused with a FileError that says `says` and names the file.
void expect_edited_model_rejected(const std::string& text, const std::string& from,
                                  const std::string& to, const std::string& says,
                                  const std::string& name) {
  std::string t = text;
  const size_t at = t.find(from);
  ASSERT_NE(at, std::string::npos) << from;
  t.replace(at, from.size(), to);
  const fs::path bad = fs::path(testing::TempDir()) / name;
  std::ofstream(bad) << t;
  try {
    PoseModel::read(bad);
    ADD_FAILURE() << "accepted: " << says;
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find(says), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
  }
}

TEST(PoseModel, NetworkModelPredictsAsItsNetworkAndReadsBack) {
  const PoseNet net = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 11);
  const PoseTrainOptions o = network_options(net);
  const std::vector<PoseSample> train = synthetic_samples(net, o.features, 120, 1);
  const std::vector<PoseSample> cal = synthetic_samples(net, o.features, 40, 2);
  PoseTrainReport report;
  const PoseModel m = PoseModel::train(train, cal, o, &report);
  ASSERT_EQ(m.regressor(), PoseRegressor::kCnn);
  EXPECT_TRUE(m.aligns());  // the offsets are what the network answers: better than 0
  EXPECT_LT(report.offset_aligned_mm, 0.5 * report.offset_given_mm);
  EXPECT_GT(m.unfamiliar_residual(), 0.0);
  const int n = pose_feature_count(o.features);
  for (int i = 0; i < 5; ++i) {
    const PoseSample& s = cal[static_cast<size_t>(i)];
    const PoseEstimate e = m.predict(s.features, s.depth_m, s.measured_share);
    float out[5];
    net.forward(s.features.ptr<float>(0) + (n - 32 * 32), out);
    for (int a = 0; a < 3; ++a) {
      EXPECT_NEAR(e.angles_deg[a], static_cast<double>(out[a]) * 30.0, 1e-4) << a;
      EXPECT_GT(e.confidence[a], 0.0);
      EXPECT_LE(e.confidence[a], 1.0);
    }
    EXPECT_NEAR(e.window_offset_m[0], static_cast<double>(out[3]) * 0.02, 1e-7);
    EXPECT_EQ(m.predict_window_offset(s.features), e.window_offset_m);
    const PoseEstimate r =
        m.predict(s.features, s.depth_m, s.measured_share, PoseKernels::kReference);
    for (int a = 0; a < 3; ++a) EXPECT_NEAR(r.angles_deg[a], e.angles_deg[a], 1e-3) << a;
  }
  // The mirror mean: the window's estimate and its mirror image's, yaw, roll and x negated back.
  {
    const PoseSample& s = cal[7];
    cv::Mat flipped = s.features.clone();
    cv::Mat px(32, 32, CV_32F, flipped.ptr<float>(0) + (n - 32 * 32));
    cv::flip(px.clone(), px, 1);
    const PoseEstimate a = m.predict(s.features, s.depth_m, s.measured_share);
    const PoseEstimate b = m.predict(flipped, s.depth_m, s.measured_share);
    const PoseEstimate mean =
        m.predict(s.features, s.depth_m, s.measured_share, PoseKernels::kFast, true);
    EXPECT_NEAR(mean.angles_deg[0], (a.angles_deg[0] - b.angles_deg[0]) / 2, 1e-9);
    EXPECT_NEAR(mean.angles_deg[1], (a.angles_deg[1] + b.angles_deg[1]) / 2, 1e-9);
    EXPECT_NEAR(mean.angles_deg[2], (a.angles_deg[2] - b.angles_deg[2]) / 2, 1e-9);
    EXPECT_NEAR(mean.window_offset_m[0], (a.window_offset_m[0] - b.window_offset_m[0]) / 2, 1e-12);
    EXPECT_NEAR(mean.window_offset_m[1], (a.window_offset_m[1] + b.window_offset_m[1]) / 2, 1e-12);
    EXPECT_EQ(mean.sigma_deg, a.sigma_deg);
  }
  const fs::path path = fs::path(testing::TempDir()) / "pose_net_model.yml.gz";
  m.write(path);
  const PoseModel back = PoseModel::read(path);
  EXPECT_EQ(back.regressor(), PoseRegressor::kCnn);
  EXPECT_TRUE(back.aligns());
  EXPECT_EQ(back.unfamiliar_residual(), m.unfamiliar_residual());
  for (int i = 0; i < 5; ++i) {
    const PoseSample& s = cal[static_cast<size_t>(i)];
    const PoseEstimate a = m.predict(s.features, s.depth_m, s.measured_share);
    const PoseEstimate b = back.predict(s.features, s.depth_m, s.measured_share);
    EXPECT_EQ(a.angles_deg, b.angles_deg);
    EXPECT_EQ(a.sigma_deg, b.sigma_deg);
    EXPECT_EQ(a.window_offset_m, b.window_offset_m);
  }
  // A window unlike every calibration window (its PCA residual above theirs): the largest sigma.
  cv::Mat odd = cal[0].features.clone();
  odd.colRange(n - 32 * 32, n).setTo(25.0);
  const PoseEstimate u = m.predict(odd, 2.0, 0.9);
  const PoseEstimate f = m.predict(cal[0].features, 2.0, 0.9);
  for (int a = 0; a < 3; ++a) EXPECT_GT(u.sigma_deg[a], f.sigma_deg[a]) << a;
  // A window without contrast (a flat image: every standardised pixel 0): the largest sigma.
  cv::Mat flat = cal[0].features.clone();
  flat.colRange(n - 32 * 32, n).setTo(0.0);
  const PoseEstimate z = m.predict(flat, 2.0, 0.9);
  for (int a = 0; a < 3; ++a) EXPECT_EQ(z.sigma_deg[a], 180.0) << a;
}

TEST(PoseModel, NetworkOffsetsThatDoNotBeatTheGivenCentreAreDropped) {
  const PoseNet net = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 12);
  const PoseTrainOptions o = network_options(net);
  std::vector<PoseSample> train = synthetic_samples(net, o.features, 60, 3);
  std::vector<PoseSample> cal = synthetic_samples(net, o.features, 30, 4);
  for (PoseSample& s : cal) s.window_offset_m = {0, 0, 0};  // the given centres are exact
  PoseTrainReport report;
  const PoseModel m = PoseModel::train(train, cal, o, &report);
  EXPECT_FALSE(m.aligns());
  EXPECT_EQ(m.network().outputs(), 3);
  EXPECT_EQ(m.predict_window_offset(cal[0].features), cv::Vec2d(0, 0));
}

TEST(PoseModel, NetworkModelsNeedPixelsANetworkAndVersion6) {
  const PoseNet net = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 13);
  PoseTrainOptions o = network_options(net);
  EXPECT_NO_THROW(o.validate());
  PoseTrainOptions no_net = o;
  no_net.network = nullptr;
  EXPECT_THROW(no_net.validate(), OptionError);
  PoseTrainOptions no_pixels = o;
  no_pixels.features.pixels = false;
  EXPECT_THROW(no_pixels.validate(), OptionError);
  const PoseNet small = random_net(16, {{8, 3}}, {3}, 14);
  PoseTrainOptions wrong_side = o;
  wrong_side.network = &small;
  EXPECT_THROW(wrong_side.validate(), OptionError);

  const std::vector<PoseSample> train = synthetic_samples(net, o.features, 40, 5);
  const std::vector<PoseSample> cal = synthetic_samples(net, o.features, 20, 6);
  const PoseModel m = PoseModel::train(train, cal, o);
  const fs::path path = fs::path(testing::TempDir()) / "pose_net_model.yml";
  m.write(path);
  const std::string text = file_text(path);
  const auto rejected = [&](const std::string& from, const std::string& to,
                            const std::string& says) {
    expect_edited_model_rejected(text, from, to, says, "pose_net_bad.yml");
  };
  rejected("version: 7", "version: 5", "expected svr, krr or (version 6) cnn");
  rejected("pixels: 1", "pixels: 0", "'feature_mean' must be");  // the HOG's length
  rejected("unfamiliar_residual:", "unfamiliar_residua:", "no 'unfamiliar_residual'");
  rejected("network:", "networks:", "no 'network' map");
  rejected("input_side: 32", "input_side: 16", "network");
}

TEST(PoseModel, EnsembleAveragesItsNetworksAndReadsBack) {
  const PoseNet net = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 21);
  const PoseNet other = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 22);
  const PoseTrainOptions o = network_options(net);
  const std::vector<PoseSample> train = synthetic_samples(net, o.features, 120, 7);
  const std::vector<PoseSample> cal = synthetic_samples(net, o.features, 40, 8);
  const PoseModel single = PoseModel::train(train, cal, o);
  ASSERT_TRUE(single.aligns());
  PoseModel m = single;
  m.add_network(other);
  EXPECT_EQ(single.networks(), 1);
  EXPECT_EQ(m.networks(), 2);
  EXPECT_NE(m.regressor_summary().find("the mean of 2 networks"), std::string::npos);
  const int n = pose_feature_count(o.features);
  for (int i = 0; i < 6; ++i) {
    const PoseSample& s = cal[static_cast<size_t>(i)];
    float a[5], b[5];
    net.forward(s.features.ptr<float>(0) + (n - 32 * 32), a);
    other.forward(s.features.ptr<float>(0) + (n - 32 * 32), b);
    for (const bool mirror : {false, true}) {
      const PoseEstimate one =
          single.predict(s.features, s.depth_m, s.measured_share, PoseKernels::kFast, mirror);
      const PoseEstimate e =
          m.predict(s.features, s.depth_m, s.measured_share, PoseKernels::kFast, mirror);
      // The confidence is the first network's; the angles the mean of both.
      EXPECT_EQ(e.sigma_deg, one.sigma_deg);
      if (mirror) continue;
      for (int k = 0; k < 3; ++k) {
        const double mean = (static_cast<double>(a[k]) + static_cast<double>(b[k])) / 2;
        EXPECT_NEAR(e.angles_deg[k], mean * 30.0, 1e-4) << k;
        EXPECT_GT(std::abs(e.angles_deg[k] - one.angles_deg[k]), 1e-3) << k;
      }
      EXPECT_NEAR(e.window_offset_m[0],
                  (static_cast<double>(a[3]) + static_cast<double>(b[3])) / 2 * 0.02, 1e-7);
    }
    // The first look (the window's move) asks the first network alone: one forward pass.
    EXPECT_EQ(m.predict_window_offset(s.features), single.predict_window_offset(s.features));
  }
  const fs::path path = fs::path(testing::TempDir()) / "pose_ensemble_model.yml.gz";
  m.write(path);
  const PoseModel back = PoseModel::read(path);
  ASSERT_EQ(back.networks(), 2);
  for (int i = 0; i < 6; ++i) {
    const PoseSample& s = cal[static_cast<size_t>(i)];
    for (const bool mirror : {false, true}) {
      const PoseEstimate x =
          m.predict(s.features, s.depth_m, s.measured_share, PoseKernels::kFast, mirror);
      const PoseEstimate y =
          back.predict(s.features, s.depth_m, s.measured_share, PoseKernels::kFast, mirror);
      EXPECT_EQ(x.angles_deg, y.angles_deg);
      EXPECT_EQ(x.sigma_deg, y.sigma_deg);
      EXPECT_EQ(x.window_offset_m, y.window_offset_m);
    }
  }
  // A network that reads another window or answers otherwise is refused.
  EXPECT_THROW(m.add_network(random_net(16, {{8, 3}}, {5}, 23)), Error);
  EXPECT_THROW(m.add_network(random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 3}, 24)), Error);
  EXPECT_EQ(m.networks(), 2);
  // A model without the offsets keeps an added network's angles and drops its offsets.
  PoseTrainOptions o3 = o;
  const PoseNet net3 = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 3}, 27);
  o3.network = &net3;
  PoseModel three = PoseModel::train(train, cal, o3);
  ASSERT_EQ(three.network().outputs(), 3);
  three.add_network(other);
  EXPECT_EQ(three.network_at(1).outputs(), 3);
  {
    const PoseSample& s = cal[0];
    float a[5], b[5];
    net3.forward(s.features.ptr<float>(0) + (n - 32 * 32), a);
    other.forward(s.features.ptr<float>(0) + (n - 32 * 32), b);
    const PoseEstimate e = three.predict(s.features, s.depth_m, s.measured_share);
    EXPECT_NEAR(e.angles_deg[1], (static_cast<double>(a[1]) + static_cast<double>(b[1])) / 2 * 30.0,
                1e-4);
    EXPECT_EQ(e.window_offset_m, cv::Vec2d(0, 0));
  }
}

TEST(PoseModel, MalformedEnsemblesAreRejectedNamingTheFile) {
  const PoseNet net = random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 25);
  const PoseTrainOptions o = network_options(net);
  PoseModel m = PoseModel::train(synthetic_samples(net, o.features, 40, 9),
                                 synthetic_samples(net, o.features, 20, 10), o);
  m.add_network(random_net(32, {{16, 5}, {32, 3}, {64, 3}}, {128, 5}, 26));
  const fs::path path = fs::path(testing::TempDir()) / "pose_ensemble.yml";
  m.write(path);
  const std::string text = file_text(path);
  const auto rejected = [&](const std::string& from, const std::string& to,
                            const std::string& says) {
    expect_edited_model_rejected(text, from, to, says, "pose_ensemble_bad.yml");
  };
  rejected("version: 7", "version: 6", "'ensemble' needs version 7");
  rejected("ensemble:", "ensemble: 3\nensemble_:", "'ensemble' must be a list");
  // The ensemble's network is the second "input_side" in the file.
  const size_t first = text.find("input_side: 32");
  ASSERT_NE(first, std::string::npos);
  const size_t second = text.find("input_side: 32", first + 1);
  ASSERT_NE(second, std::string::npos);
  std::string t = text;
  t.replace(second, 14, "input_side: 16");
  const fs::path bad = fs::path(testing::TempDir()) / "pose_ensemble_side.yml";
  std::ofstream(bad) << t;
  try {
    PoseModel::read(bad);
    ADD_FAILURE() << "accepted an ensemble network of another side";
  } catch (const FileError& e) {
    EXPECT_NE(std::string(e.what()).find("ensemble network 1"), std::string::npos) << e.what();
  }
}

#if HEADLOC_HAVE_DLIB
// Windows whose "angles" are linear in a few image statistics: learnable in a few epochs.
std::vector<PoseSample> learnable_samples(int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0.f, 1.f);
  std::vector<PoseSample> out;
  for (int i = 0; i < count; ++i) {
    PoseSample s;
    s.features.create(1, 32 * 32, CV_32F);
    const float a = g(rng), b = g(rng);
    for (int r = 0; r < 32; ++r) {
      for (int c = 0; c < 32; ++c) {
        s.features.at<float>(r * 32 + c) = a * (static_cast<float>(c) - 15.5f) / 16.f +
                                           b * (static_cast<float>(r) - 15.5f) / 16.f +
                                           0.3f * g(rng);
      }
    }
    s.angles_deg = {30.0 * static_cast<double>(a), 15.0 * static_cast<double>(b), 0.0};
    s.window_offset_m = {0.01 * static_cast<double>(b), 0.0, 0.0};
    s.identity = i;
    out.push_back(s);
  }
  return out;
}

// A fifth of the training yaws wrong by +60 deg: the squared error follows the wrong labels (its
// minimiser is their mean, 12 deg off), Huber's loss much less (its minimiser is near the
// median); both are validated on clean labels.
TEST(PoseNetTrain, HuberLossIsLessPulledByWrongLabels) {
  std::vector<PoseSample> fit = learnable_samples(512, 3);
  const std::vector<PoseSample> val = learnable_samples(64, 4);
  for (size_t i = 0; i < fit.size(); i += 5) fit[i].angles_deg[0] += 60.0;
  PoseNetTrainOptions o;
  o.epochs = 3;
  o.batch = 32;
  PoseNetTrainReport squared, huber;
  train_pose_net(fit, val, o, &squared);
  o.huber_delta_deg = 5.0;
  train_pose_net(fit, val, o, &huber);
  // The mean signed yaw error on the clean validation labels (the wrong ones pull it up).
  const auto bias = [&](const PoseNetTrainReport& r) {
    double b = 0.0;
    for (size_t i = 0; i < val.size(); ++i) {
      b += static_cast<double>(r.validation_outputs[i][0]) * 30.0 - val[i].angles_deg[0];
    }
    return b / static_cast<double>(val.size());
  };
  const double bs = bias(squared), bh = bias(huber);
  std::cout << "validation yaw bias: squared error " << bs << " deg, Huber " << bh << " deg\n";
  EXPECT_GT(bs, 6.0);  // about 12 deg: a fifth of +60
  EXPECT_LT(bh, 0.5 * bs) << bs << " " << bh;
  EXPECT_LT(huber.validation_mae_deg[static_cast<size_t>(huber.best_epoch)][0],
            squared.validation_mae_deg[static_cast<size_t>(squared.best_epoch)][0]);
  PoseNetTrainOptions bad = o;
  bad.huber_delta_deg = -1.0;
  EXPECT_THROW(bad.validate(), OptionError);
}

TEST(PoseNetTrain, ConvertedNetworkGivesDlibsOutputsAndTrainingRepeats) {
  const std::vector<PoseSample> fit = learnable_samples(512, 1), val = learnable_samples(64, 2);
  PoseNetTrainOptions o;
  o.epochs = 3;
  o.batch = 32;
  PoseNetTrainReport r1, r2;
  const PoseNet a = train_pose_net(fit, val, o, &r1);
  const PoseNet b = train_pose_net(fit, val, o, &r2);
  ASSERT_EQ(r1.validation_outputs.size(), val.size());
  ASSERT_EQ(a.outputs(), 5);
  // The converted weights run by our forward pass give dlib's outputs.
  for (size_t i = 0; i < val.size(); ++i) {
    float out[5], ref[5];
    a.forward(val[i].features.ptr<float>(0), out);
    a.forward_reference(val[i].features.ptr<float>(0), ref);
    for (int k = 0; k < 5; ++k) {
      EXPECT_NEAR(out[k], r1.validation_outputs[i][k], 1e-4) << i << " " << k;
      EXPECT_NEAR(ref[k], r1.validation_outputs[i][k], 1e-4) << i << " " << k;
    }
  }
  // The same seed, the same network.
  ASSERT_EQ(a.summary(), b.summary());
  for (size_t l = 0; l < a.conv().size(); ++l) {
    EXPECT_EQ(cv::norm(a.conv()[l].weights, b.conv()[l].weights, cv::NORM_INF), 0.0) << l;
  }
  for (size_t l = 0; l < a.dense().size(); ++l) {
    EXPECT_EQ(cv::norm(a.dense()[l].weights, b.dense()[l].weights, cv::NORM_INF), 0.0) << l;
  }
  // It learned: yaw well under a constant's mean |error| (24 deg for 30 |N(0, 1)|).
  EXPECT_LT(r1.validation_mae_deg[static_cast<size_t>(r1.best_epoch)][0], 8.0);
  PoseNetTrainOptions bad = o;
  bad.epochs = 0;
  EXPECT_THROW(bad.validate(), OptionError);
  EXPECT_THROW(train_pose_net({}, val, o), Error);
}
#endif

}  // namespace
}  // namespace headloc
