// Skin classification of a 640x480 frame on one core: headloc's look-up table (plus the seed's
// dilation) against OpenCV's cvtColor(BGR2YCrCb) + inRange (+ dilate), in the same run.
// The frame is a real 640x480 photo (data/skin/pratheepan/FamilyPhoto/CDVP-group.jpg), the model
// the shipped default (models/skin_default.yml).
#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/core/image_io.h"
#include "headloc/skin/skin_model.h"

namespace {

using namespace headloc;

const std::string kSource = HEADLOC_SOURCE_DIR;

const cv::Mat& frame() {
  static const cv::Mat f =
      load_image(kSource + "/data/skin/pratheepan/FamilyPhoto/CDVP-group.jpg", ImageMode::kColor);
  return f;
}

const SkinModel& model() {
  static const SkinModel m = read_skin_model(kSource + "/models/skin_default.yml");
  return m;
}

void set_pixels(benchmark::State& state) {
  state.SetItemsProcessed(state.iterations() * static_cast<int64_t>(frame().total()));
  state.counters["frame_px"] = static_cast<double>(frame().total());
}

void BM_HeadlocLut(benchmark::State& state) {
  cv::setNumThreads(1);
  SkinClassifierOptions o;
  o.lut_bits = static_cast<int>(state.range(0));
  const SkinClassifier c(model(), o);
  cv::Mat mask;
  for (auto _ : state) {
    c.classify(frame(), mask);
    benchmark::DoNotOptimize(mask.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_HeadlocLut)->Arg(6)->Arg(7)->Arg(8)->Unit(benchmark::kMicrosecond);

void BM_HeadlocLutDilate3(benchmark::State& state) {
  cv::setNumThreads(1);
  SkinClassifierOptions o;
  o.dilate = true;
  const SkinClassifier c(model(), o);
  cv::Mat mask;
  for (auto _ : state) {
    c.classify(frame(), mask);
    benchmark::DoNotOptimize(mask.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_HeadlocLutDilate3)->Unit(benchmark::kMicrosecond);

void BM_HeadlocLutGrayWorldDilate3(benchmark::State& state) {
  cv::setNumThreads(1);
  SkinClassifierOptions o;
  o.dilate = true;
  o.gray_world = GrayWorldMode::kEveryFrame;
  const SkinClassifier c(model(), o);
  cv::Mat mask;
  for (auto _ : state) {
    c.classify(frame(), mask);
    benchmark::DoNotOptimize(mask.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_HeadlocLutGrayWorldDilate3)->Unit(benchmark::kMicrosecond);

void BM_HeadlocRuleDilate3(benchmark::State& state) {
  cv::setNumThreads(1);
  SkinClassifierOptions o;
  o.dilate = true;
  const SkinClassifier c = SkinClassifier::rule_based(o);
  cv::Mat mask;
  for (auto _ : state) {
    c.classify(frame(), mask);
    benchmark::DoNotOptimize(mask.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_HeadlocRuleDilate3)->Unit(benchmark::kMicrosecond);

// The OpenCV peer: a YCrCb box (Chai & Ngan's Cr 133..173, Cb 77..127), buffers preallocated.
void BM_OpenCvYCrCbInRange(benchmark::State& state) {
  cv::setNumThreads(1);
  cv::Mat ycrcb, mask;
  for (auto _ : state) {
    cv::cvtColor(frame(), ycrcb, cv::COLOR_BGR2YCrCb);
    cv::inRange(ycrcb, cv::Scalar(0, 133, 77), cv::Scalar(255, 173, 127), mask);
    benchmark::DoNotOptimize(mask.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_OpenCvYCrCbInRange)->Unit(benchmark::kMicrosecond);

void BM_OpenCvYCrCbInRangeDilate3(benchmark::State& state) {
  cv::setNumThreads(1);
  cv::Mat ycrcb, mask, dilated;
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
  for (auto _ : state) {
    cv::cvtColor(frame(), ycrcb, cv::COLOR_BGR2YCrCb);
    cv::inRange(ycrcb, cv::Scalar(0, 133, 77), cv::Scalar(255, 173, 127), mask);
    cv::dilate(mask, dilated, kernel);
    benchmark::DoNotOptimize(dilated.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_OpenCvYCrCbInRangeDilate3)->Unit(benchmark::kMicrosecond);

// The dilation alone: in place (headloc) against cv::dilate.
void BM_HeadlocDilateInPlace3(benchmark::State& state) {
  cv::Mat mask;
  SkinClassifier(model()).classify(frame(), mask);
  cv::Mat work = mask.clone();
  for (auto _ : state) {
    mask.copyTo(work);
    dilate_mask_in_place(work, 3);
    benchmark::DoNotOptimize(work.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_HeadlocDilateInPlace3)->Unit(benchmark::kMicrosecond);

void BM_OpenCvDilate3(benchmark::State& state) {
  cv::setNumThreads(1);
  cv::Mat mask, work, out;
  SkinClassifier(model()).classify(frame(), mask);
  const cv::Mat kernel = cv::getStructuringElement(cv::MORPH_RECT, {3, 3});
  for (auto _ : state) {
    mask.copyTo(work);
    cv::dilate(work, out, kernel);
    benchmark::DoNotOptimize(out.data);
  }
  set_pixels(state);
}
BENCHMARK(BM_OpenCvDilate3)->Unit(benchmark::kMicrosecond);

}  // namespace

BENCHMARK_MAIN();
