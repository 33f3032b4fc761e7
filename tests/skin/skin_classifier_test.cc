// The classifier against slow references: the rule over every colour, the look-up table against
// per-pixel bucket scores, the in-place dilation against cv::dilate, Gray-World, buffer reuse.
#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/skin/skin_model.h"
#include "test_util.h"

namespace headloc {
namespace {

using skin_test::random_bgr;
using skin_test::random_model;

TEST(SkinRule, FastRuleEqualsTheSeedsRuleOnAllColours) {
  const SkinClassifier rule = SkinClassifier::rule_based();
  cv::Mat slice(256, 256, CV_8UC3), mask;
  for (int b = 0; b < 256; ++b) {
    for (int g = 0; g < 256; ++g)
      for (int r = 0; r < 256; ++r)
        slice.at<cv::Vec3b>(g, r) =
            cv::Vec3b(static_cast<uint8_t>(b), static_cast<uint8_t>(g), static_cast<uint8_t>(r));
    rule.classify(slice, mask);
    for (int g = 0; g < 256; ++g)
      for (int r = 0; r < 256; ++r)
        ASSERT_EQ(mask.at<uint8_t>(g, r) != 0, skin_rule(r, g, b))
            << "R " << r << " G " << g << " B " << b;
  }
}

TEST(SkinRule, KnownColours) {
  EXPECT_TRUE(skin_rule(200, 150, 120));   // a typical light skin tone
  EXPECT_FALSE(skin_rule(90, 50, 30));     // R <= 95
  EXPECT_FALSE(skin_rule(200, 190, 120));  // |R - G| <= 15
  EXPECT_FALSE(skin_rule(200, 150, 210));  // R <= B
  EXPECT_FALSE(skin_rule(120, 120, 120));  // grey
}

TEST(SkinClassifier, LookUpTableMatchesPerPixelBucketScores) {
  const SkinModel m = random_model(21);
  const std::vector<float> buckets = skin_bucket_scores(m);
  SkinClassifierOptions o;
  o.lut_bits = 8;  // exact: every colour is its own cell
  const SkinClassifier c(m, o);
  const cv::Mat img = random_bgr(97, 131, 5);
  cv::Mat mask;
  c.classify(img, mask);
  ASSERT_EQ(mask.type(), CV_8UC1);
  ASSERT_EQ(mask.size(), img.size());
  int skin = 0;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
      const bool expected =
          static_cast<double>(
              buckets[static_cast<size_t>(skin_bucket_index(m, p[0], p[1], p[2]))]) > m.threshold;
      ASSERT_EQ(mask.at<uint8_t>(y, x), expected ? 255 : 0) << "at " << x << "," << y;
      skin += expected;
    }
  EXPECT_GT(skin, 0);
  EXPECT_LT(skin, img.rows * img.cols);
}

TEST(SkinClassifier, CoarseTableUsesTheCellCentreScore) {
  const SkinModel m = random_model(22);
  for (int bits : {5, 6, 7}) {
    SkinClassifierOptions o;
    o.lut_bits = bits;
    const SkinClassifier c(m, o);
    const std::vector<float> lut = skin_lut_scores(m, bits);
    const cv::Mat img = random_bgr(40, 50, 6);
    cv::Mat mask;
    c.classify(img, mask);
    const int s = 8 - bits;
    for (int y = 0; y < img.rows; ++y)
      for (int x = 0; x < img.cols; ++x) {
        const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
        const size_t idx = (static_cast<size_t>(p[0] >> s) << (2 * bits)) |
                           (static_cast<size_t>(p[1] >> s) << bits) |
                           static_cast<size_t>(p[2] >> s);
        ASSERT_EQ(mask.at<uint8_t>(y, x), static_cast<double>(lut[idx]) > m.threshold ? 255 : 0);
      }
  }
}

TEST(SkinClassifier, ThresholdOverrideAndNonEmptyRule) {
  const SkinModel m = random_model(23);
  const cv::Mat img = random_bgr(60, 60, 7);
  SkinClassifierOptions lo, hi;
  lo.override_threshold = hi.override_threshold = true;
  lo.threshold = -1e9;
  hi.threshold = 1e9;
  cv::Mat a, b;
  SkinClassifier(m, lo).classify(img, a);
  SkinClassifier(m, hi).classify(img, b);
  EXPECT_EQ(cv::countNonZero(a), img.rows * img.cols);
  EXPECT_EQ(cv::countNonZero(b), 0);
  SkinModel ne = m;
  ne.decision = SkinDecision::kNonEmptyBucket;
  cv::Mat c;
  SkinClassifier(ne, SkinClassifierOptions{}).classify(img, c);
  // The default table has 6 bits a channel: a pixel takes the score (+1 non-empty, -1 empty) of
  // its cell's centre colour.
  const std::vector<float> lut = skin_lut_scores(ne, 6);
  int skin = 0;
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) {
      const cv::Vec3b p = img.at<cv::Vec3b>(y, x);
      const size_t idx = (static_cast<size_t>(p[0] >> 2) << 12) |
                         (static_cast<size_t>(p[1] >> 2) << 6) | static_cast<size_t>(p[2] >> 2);
      ASSERT_EQ(c.at<uint8_t>(y, x) != 0, lut[idx] > 0) << "at " << x << "," << y;
      skin += lut[idx] > 0;
    }
  EXPECT_GT(skin, 0);
}

TEST(SkinClassifier, RuleGateNeedsBothTests) {
  SkinModel m = random_model(24);
  m.rule_gate = true;
  SkinModel plain = m;
  plain.rule_gate = false;
  // Colours at the centres of 6-bit cells, where the table's rule test is exact.
  cv::Mat img = random_bgr(80, 80, 8);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x)
      for (int c = 0; c < 3; ++c) {
        uint8_t& v = img.at<cv::Vec3b>(y, x)[c];
        v = static_cast<uint8_t>((v & ~3) + 2);
      }
  cv::Mat gated, hist, rule;
  SkinClassifier(m, SkinClassifierOptions{}).classify(img, gated);
  SkinClassifier(plain, SkinClassifierOptions{}).classify(img, hist);
  SkinClassifier::rule_based().classify(img, rule);
  cv::Mat both;
  cv::bitwise_and(hist, rule, both);
  EXPECT_GT(cv::countNonZero(rule), 0);
  EXPECT_EQ(cv::countNonZero(gated != both), 0);
}

TEST(SkinDilation, InPlaceEqualsOpenCv) {
  cv::RNG rng(9);
  const std::vector<cv::Size> sizes = {{1, 1}, {2, 3}, {17, 5}, {64, 48}, {5000, 7}, {3, 40}};
  for (const cv::Size& size : sizes)
    for (int k : {3, 5, 7, 31})
      for (double density : {0.01, 0.2}) {
        cv::Mat noise(size, CV_32F);
        rng.fill(noise, cv::RNG::UNIFORM, 0, 1);
        cv::Mat mask = noise < density;
        cv::Mat expected;
        cv::dilate(mask, expected, cv::getStructuringElement(cv::MORPH_RECT, {k, k}));
        dilate_mask_in_place(mask, k);
        ASSERT_EQ(cv::countNonZero(mask != expected), 0)
            << "size " << size << " k " << k << " density " << density;
      }
  // A region of interest of a larger image (rows not contiguous) is dilated in place too.
  cv::Mat big(50, 60, CV_8UC1, cv::Scalar(0));
  big.at<uint8_t>(20, 30) = 255;
  cv::Mat roi = big(cv::Rect(10, 10, 30, 30));
  cv::Mat expected;
  cv::dilate(roi, expected, cv::getStructuringElement(cv::MORPH_RECT, {5, 5}));
  dilate_mask_in_place(roi, 5);
  EXPECT_EQ(cv::countNonZero(roi != expected), 0);
  EXPECT_EQ(cv::countNonZero(big), 25);
}

TEST(SkinClassifier, DilationOptionMatchesOpenCv) {
  const SkinModel m = random_model(25);
  SkinClassifierOptions o;
  o.dilate = false;
  const cv::Mat img = random_bgr(48, 64, 10);
  cv::Mat raw, dilated;
  SkinClassifier(m, o).classify(img, raw);
  o.dilate = true;
  o.dilation_size = 5;
  SkinClassifier(m, o).classify(img, dilated);
  cv::Mat expected;
  cv::dilate(raw, expected, cv::getStructuringElement(cv::MORPH_RECT, {5, 5}));
  EXPECT_EQ(cv::countNonZero(dilated != expected), 0);
}

TEST(SkinClassifier, FusedDilationEqualsPixelsThenOpenCvDilate) {
  // Small frames take the fused one-pass path, wide ones (or large elements) the in-place one.
  const SkinModel m = random_model(30);
  const std::vector<cv::Size> sizes = {{1, 1}, {7, 3}, {64, 48}, {640, 12}, {4097, 5}};
  for (const cv::Size& size : sizes)
    for (int k : {3, 5, 9, 31})
      for (const bool rule : {false, true})
        for (const bool gains : {false, true}) {
          SkinClassifierOptions o;
          o.dilate = true;
          o.dilation_size = k;
          const SkinClassifier c = rule ? SkinClassifier::rule_based(o) : SkinClassifier(m, o);
          const cv::Mat img = random_bgr(size.height, size.width, 13);
          ChannelGains g;
          if (gains) g.bgr = {1.1f, 0.9f, 1.3f};
          cv::Mat fused, raw, expected;
          c.classify(img, fused, g);
          c.classify_pixels(img, raw, g);
          cv::dilate(raw, expected, cv::getStructuringElement(cv::MORPH_RECT, {k, k}));
          ASSERT_EQ(cv::countNonZero(fused != expected), 0)
              << size << " k " << k << " rule " << rule << " gains " << gains;
        }
}

TEST(SkinClassifier, ReusesTheMaskBuffer) {
  const SkinClassifier c(random_model(26));
  const cv::Mat img = random_bgr(48, 64, 11);
  cv::Mat mask;
  c.classify(img, mask);
  const uint8_t* data = mask.data;
  for (int i = 0; i < 3; ++i) c.classify(img, mask);
  EXPECT_EQ(mask.data, data);
}

TEST(GrayWorld, GainsEqualiseTheChannelMeans) {
  cv::Mat img(10, 10, CV_8UC3, cv::Scalar(50, 100, 150));  // B G R
  const ChannelGains g = gray_world_gains(img);
  constexpr float kGainTol = 1e-6f;
  EXPECT_NEAR(g.bgr[0], 2.0f, kGainTol);
  EXPECT_NEAR(g.bgr[1], 1.0f, kGainTol);
  EXPECT_NEAR(g.bgr[2], 100.0f / 150.0f, kGainTol);
  const cv::Mat black(4, 4, CV_8UC3, cv::Scalar(0, 0, 0));
  const ChannelGains gb = gray_world_gains(black);
  EXPECT_EQ(gb.bgr[0], 1.0f);
}

TEST(GrayWorld, ClassifyingWithGainsEqualsClassifyingTheScaledImage) {
  const cv::Mat img = random_bgr(30, 40, 12);
  ChannelGains g;
  g.bgr = {1.25f, 0.8f, 1.1f};
  cv::Mat scaled(img.size(), CV_8UC3);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x)
      for (int c = 0; c < 3; ++c)
        scaled.at<cv::Vec3b>(y, x)[c] = static_cast<uint8_t>(
            std::clamp(std::round(static_cast<float>(img.at<cv::Vec3b>(y, x)[c]) *
                                  g.bgr[static_cast<size_t>(c)]),
                       0.0f, 255.0f));
  for (const bool rule : {false, true}) {
    SkinClassifierOptions o;
    const SkinClassifier c =
        rule ? SkinClassifier::rule_based(o) : SkinClassifier(random_model(27), o);
    cv::Mat a, b;
    c.classify(img, a, g);
    c.classify(scaled, b, ChannelGains{});
    EXPECT_EQ(cv::countNonZero(a != b), 0) << (rule ? "rule" : "model");
  }
  // kEveryFrame computes the gains of the frame itself.
  SkinClassifierOptions every;
  every.gray_world = GrayWorldMode::kEveryFrame;
  const SkinClassifier c = SkinClassifier::rule_based(every);
  EXPECT_TRUE(c.uses_gray_world());
  cv::Mat a, b;
  c.classify(img, a);
  c.classify(img, b, gray_world_gains(img));
  EXPECT_EQ(cv::countNonZero(a != b), 0);
  SkinModel gw = random_model(28);
  gw.gray_world = true;
  EXPECT_TRUE(SkinClassifier(gw).uses_gray_world());
  EXPECT_FALSE(SkinClassifier(random_model(28)).uses_gray_world());
}

TEST(SkinClassifier, BadInputAndOptionsAreClearErrors) {
  const SkinClassifier c(random_model(29));
  cv::Mat mask;
  EXPECT_MESSAGE_HAS([&] { c.classify(cv::Mat(), mask); }, "expected a non-empty 8-bit BGR image");
  EXPECT_MESSAGE_HAS([&] { c.classify(cv::Mat(4, 4, CV_8UC1, cv::Scalar(0)), mask); },
                     "8-bit BGR image, got 4x4");
  SkinClassifierOptions o;
  o.dilation_size = 4;
  EXPECT_MESSAGE_HAS([&] { SkinClassifier(random_model(1), o); }, "dilation_size = 4");
  o = {};
  o.lut_bits = 9;
  EXPECT_MESSAGE_HAS([&] { SkinClassifier(random_model(1), o); }, "lut_bits = 9");
  SkinModel bad = random_model(1);
  bad.skin_counts.clear();
  EXPECT_MESSAGE_HAS([&] { SkinClassifier(bad, SkinClassifierOptions{}); }, "histograms hold 0");
}

}  // namespace
}  // namespace headloc
