// headloc skin: classify the skin pixels of a photo with a trained model (or the rule-based
// classifier) and write the mask (255 skin, 0 not), optionally an overlay and a score against a
// ground-truth mask.
#include <algorithm>
#include <iomanip>
#include <iostream>
#include <vector>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/image_io.h"
#include "headloc/core/timer.h"
#include "headloc/skin/skin_model.h"
#include "headloc/skin/skin_training.h"

namespace headloc::app {

int skin_command(int argc, char** argv) {
  po::options_description desc("headloc skin options");
  std::string model_path, image, out, overlay, truth, gray_world = "model";
  SkinClassifierOptions o;
  bool rule = false;
  double threshold = 0;
  int repeat = 1;
  desc.add_options()("help,h", "show this help")(
      "model", po::value(&model_path), "skin model (headloc-train-skin; models/skin_default.yml)")(
      "image", po::value(&image)->required(), "photo to classify (colour)")(
      "out", po::value(&out)->required(), "mask to write (PNG: 255 = skin, 0 = not)")(
      "overlay", po::value(&overlay), "also write the mask drawn over the photo")(
      "rule", po::bool_switch(&rule), "use the rule-based classifier instead of a model")(
      "dilate", po::bool_switch(&o.dilate), "one dilation of the mask (the seed's step)")(
      "dilation-size", po::value(&o.dilation_size)->default_value(o.dilation_size),
      "side of the square dilation element, pixels (odd, 3..31)")(
      "gray-world", po::value(&gray_world)->default_value(gray_world),
      "Gray-World compensation (eq. 7): model (as the model was trained) | on | off")(
      "threshold", po::value(&threshold), "override the model's log-likelihood-ratio threshold")(
      "lut-bits", po::value(&o.lut_bits)->default_value(o.lut_bits),
      "look-up table bits per channel (5..8)")(
      "truth", po::value(&truth),
      "ground-truth mask (white = skin): print TPR, FPR, precision, F1")(
      "repeat", po::value(&repeat)->default_value(1),
      "classify K times and print the per-run time (ms: min, median) to stderr");
  po::variables_map vm;
  if (!parse_command_line(argc, argv, desc, vm,
                          "headloc skin (--model MODEL | --rule) --image I --out MASK.png "
                          "[--overlay O.png] [--truth GT.png]"))
    return 0;
  require_option(rule != !model_path.empty(), "--model", model_path.empty() ? "(none)" : model_path,
                 "exactly one of --model MODEL or --rule");
  require_option(gray_world == "model" || gray_world == "on" || gray_world == "off", "--gray-world",
                 gray_world, "model, on or off");
  require_option(repeat >= 1 && repeat <= 100000, "--repeat", std::to_string(repeat), "1..100000");
  o.gray_world = gray_world == "on"    ? GrayWorldMode::kEveryFrame
                 : gray_world == "off" ? GrayWorldMode::kOff
                                       : GrayWorldMode::kFromModel;
  if (vm.count("threshold")) {
    o.override_threshold = true;
    o.threshold = threshold;
  }
  if (rule) {
    o.method = SkinMethod::kRule;
    if (o.gray_world == GrayWorldMode::kFromModel) o.gray_world = GrayWorldMode::kOff;
  }
  const SkinClassifier classifier =
      rule ? SkinClassifier::rule_based(o) : SkinClassifier(read_skin_model(model_path), o);
  const cv::Mat bgr = load_image(image, ImageMode::kColor);
  cv::Mat mask;
  std::vector<double> ms;
  for (int i = 0; i < repeat; ++i) {
    const Stopwatch watch;
    classifier.classify(bgr, mask);
    ms.push_back(watch.elapsed_ms());
  }
  save_image(out, mask);
  if (!overlay.empty()) save_image(overlay, draw_skin_overlay(bgr, mask));
  const double share =
      static_cast<double>(cv::countNonZero(mask)) / static_cast<double>(mask.total());
  std::cerr << "skin: " << describe(bgr) << ", " << std::fixed << std::setprecision(1)
            << 100 * share << "% skin" << (classifier.uses_gray_world() ? " (gray-world)" : "")
            << "\n";
  if (repeat > 1) {
    std::sort(ms.begin(), ms.end());
    std::cerr << std::setprecision(3) << "time per run (ms): min " << ms.front() << ", median "
              << ms[ms.size() / 2] << " over " << repeat << " runs\n";
  }
  if (!truth.empty()) {
    SkinPhotoPair pair{std::filesystem::path(image).stem().string(), image, truth, 0};
    SkinPhoto photo = load_skin_photo(pair);
    const SkinRates r = evaluate_classifier(classifier, {&photo});
    std::cout << std::setprecision(3) << "F1 " << r.f1() << "  TPR " << r.tpr() << "  FPR "
              << r.fpr() << "  precision " << r.precision() << "\n";
  }
  return 0;
}

}  // namespace headloc::app
