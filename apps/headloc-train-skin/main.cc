// headloc-train-skin: trains the skin colour model from labelled photos (and rectangles, pixel
// tables), prints its evaluation on held-back photos and writes the model file.
#include <unistd.h>

#include <cstdio>
#include <iomanip>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_model.h"
#include "headloc/skin/skin_training.h"

namespace {

using namespace headloc;
namespace fs = std::filesystem;
namespace po = boost::program_options;

constexpr const char* kProgram = "headloc-train-skin";

std::array<int, 3> parse_bins(const std::string& text) {
  std::array<int, 3> b{};
  std::vector<int> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, 'x')) {
    try {
      size_t used = 0;
      v.push_back(std::stoi(item, &used));
      if (used != item.size()) throw std::invalid_argument(item);
    } catch (const std::exception&) {
      throw OptionError("--bins = '" + text + "': expected N or AxBxC (integers 2..256)");
    }
  }
  if (v.size() == 1) v = {v[0], v[0], v[0]};
  if (v.size() != 3) throw OptionError("--bins = '" + text + "': expected N or AxBxC");
  for (size_t i = 0; i < 3; ++i) b[i] = v[i];
  return b;
}

void print_rates_row(std::ostream& os, const std::string& name, const SkinRates& r) {
  os << "  " << std::left << std::setw(36) << name << std::right << " " << fixed(r.f1(), 3) << "  "
     << fixed(r.tpr(), 3) << "  " << fixed(r.fpr(), 3) << "  " << fixed(r.precision(), 3) << "\n";
}

class Progress {
 public:
  void operator()(const SkinProgress& p) {
    const bool tty = isatty(2) != 0;
    if (p.stage != stage_) {
      if (tty && !stage_.empty()) std::cerr << "\n";
      stage_ = p.stage;
      last_ = -1;
    }
    if (tty) {
      std::cerr << "\r" << kProgram << ": " << p.stage << " " << p.done + 1 << "/" << p.total << " "
                << std::left << std::setw(40) << p.item.substr(0, 40) << std::right << std::flush;
    } else if (p.total > 0 && (p.done * 10 / p.total != last_)) {
      last_ = p.done * 10 / p.total;
      std::cerr << kProgram << ": " << p.stage << " " << p.done + 1 << "/" << p.total << " "
                << p.item << "\n";
    }
  }
  void finish() {
    if (isatty(2) != 0 && !stage_.empty()) std::cerr << "\n";
  }

 private:
  std::string stage_;
  int last_ = -1;
};

// What the command line asks for: the training options and the data.
struct TrainSkinArguments {
  SkinTrainingOptions options = default_skin_training_options();
  std::vector<std::string> images, masks, rects, pixels;
  std::string out, plot;
  int folds = 0;
  bool quiet = false;
};

// Parses and validates the options; nullopt after --help or --version.
std::optional<TrainSkinArguments> parse_arguments(int argc, char** argv) {
  TrainSkinArguments a;
  SkinTrainingOptions& o = a.options;
  std::string color_space = to_string(o.color_space),
              bins = o.bins[0] == o.bins[1] && o.bins[1] == o.bins[2]
                         ? std::to_string(o.bins[0])
                         : std::to_string(o.bins[0]) + "x" + std::to_string(o.bins[1]) + "x" +
                               std::to_string(o.bins[2]),
              decision = to_string(o.decision), on_bad = "skip";
  std::string threshold_rule = to_string(o.threshold_rule);
  bool no_refit = false, no_baselines = false, no_rule_gate = false, rule_gate = false;
  std::string augmentation = "default";
  po::options_description desc("options");
  desc.add_options()("help,h", "this help")(
      "images", po::value(&a.images), "folder of photos (repeatable); paired with masks by stem")(
      "masks", po::value(&a.masks),
      "folder of masks STEM.png or STEM_gt.png, white = skin (repeatable)")(
      "rects", po::value(&a.rects), "rects file: IMAGE X Y W H [skin|nonskin] a line (repeatable)")(
      "pixels", po::value(&a.pixels),
      "pixel table: B G R label (1 skin, 2 non-skin) a line (repeatable)")(
      "out", po::value(&a.out)->required(), "model file to write (.yml)")(
      "color-space", po::value(&color_space)->default_value(color_space),
      "normalized-rgb (seed eq. 8) | normalized-rg-intensity | ycrcb | rgb")(
      "bins", po::value(&bins)->default_value(bins), "buckets per axis: N or AxBxC (seed: 25)")(
      "decision", po::value(&decision)->default_value(decision),
      "likelihood-ratio | non-empty-bucket (the seed's rule)")(
      "smoothing", po::value(&o.smoothing_sigma)->default_value(o.smoothing_sigma),
      "Gaussian smoothing of the histograms, sigma in buckets (0 = raw counts)")(
      "pseudo-count", po::value(&o.pseudo_count)->default_value(o.pseudo_count),
      "added to every bucket before normalising")("gray-world", po::bool_switch(&o.gray_world),
                                                  "train on Gray-World compensated photos (eq. 7)")(
      "rule-gate", po::bool_switch(&rule_gate),
      "also require the rule-based test (R>95, G>40, ...): rejects skin in dim light (the "
      "default before format 2)")("no-rule-gate", po::bool_switch(&no_rule_gate),
                                  "no rule-based test (the default; kept for old command lines)")(
      "augmentation", po::value(&augmentation)->default_value(augmentation),
      "default (16 exposure, white-balance and gamma changes of every photo, docs/skin.md) | none")(
      "validation-share", po::value(&o.validation_share)->default_value(o.validation_share),
      "share of each --images folder held back to choose the threshold")(
      "test-share", po::value(&o.test_share)->default_value(o.test_share),
      "share of each --images folder held back for the report only (0: report on validation)")(
      "threshold-folds", po::value(&o.threshold_folds)->default_value(o.threshold_folds),
      "choose the threshold by K-fold cross-validation over the non-test photos (0: on the "
      "--validation-share split alone)")(
      "threshold-rule", po::value(&threshold_rule)->default_value(threshold_rule),
      "median-of-folds (each fold's best-F1 threshold, median) | pooled (best F1 of all "
      "out-of-fold pixels) | target-fpr (lowest threshold with out-of-fold FPR <= --target-fpr)")(
      "target-fpr", po::value(&o.target_fpr)->default_value(o.target_fpr),
      "false-positive rate on held-out photos for --threshold-rule target-fpr")(
      "seed", po::value(&o.seed)->default_value(o.seed), "random seed of the split")(
      "no-refit", po::bool_switch(&no_refit),
      "do not add the validation photos after choosing the threshold")(
      "lut-bits", po::value(&o.lut_bits)->default_value(o.lut_bits),
      "look-up table bits per channel the evaluation uses, 5..7")(
      "dilation", po::value(&o.dilation_size)->default_value(o.dilation_size),
      "dilation size for the dilated evaluation")("no-baselines", po::bool_switch(&no_baselines),
                                                  "do not score the seed's model and the rule")(
      "on-bad-pair", po::value(&on_bad)->default_value(on_bad),
      "skip | stop: what to do with a bad photo/mask pair")(
      "max-grey-share", po::value(&o.mask.max_grey_share)->default_value(o.mask.max_grey_share),
      "share of grey mask pixels tolerated (thresholded at 128)")(
      "folds", po::value(&a.folds)->default_value(0),
      "also run K-fold cross-validation by photo (K >= 2) and print its pooled scores")(
      "plot", po::value(&a.plot), "write the ROC curve (with the rule-based point) to this PNG")(
      "quiet,q", po::bool_switch(&a.quiet), "no progress on stderr");
  po::variables_map vm;
  if (!app::parse_command_line(
          argc, argv, desc, vm,
          std::string(kProgram) + " --images DIR --masks DIR [--rects F] [--pixels F] --out MODEL"))
    return std::nullopt;
  o.color_space = parse_skin_color_space(color_space);
  o.bins = parse_bins(bins);
  o.decision = parse_skin_decision(decision);
  o.refit = !no_refit;
  o.threshold_rule = parse_skin_threshold_rule(threshold_rule);
  if (rule_gate && no_rule_gate) throw OptionError("--rule-gate and --no-rule-gate contradict");
  o.rule_gate = rule_gate;
  require_option(augmentation == "default" || augmentation == "none", "--augmentation",
                 augmentation, "default or none");
  o.augmentation = augmentation == "default" ? default_skin_augmentation() : SkinAugmentation{};
  o.baselines = !no_baselines;
  require_option(on_bad == "skip" || on_bad == "stop", "--on-bad-pair", on_bad, "skip or stop");
  o.on_bad_pair = on_bad == "stop" ? BadPairPolicy::kStop : BadPairPolicy::kSkip;
  {
    std::string cmd = kProgram;
    for (int i = 1; i < argc; ++i) cmd += std::string(" ") + argv[i];
    o.command = cmd;
  }
  o.validate();
  if (a.images.empty() && a.rects.empty() && a.pixels.empty())
    throw OptionError("no training data: give --images/--masks, --rects or --pixels");
  if (a.images.empty() != a.masks.empty()) throw OptionError("--images and --masks go together");
  return a;
}

// The photos paired with their masks (a photo without one is skipped or stops the run, as
// --on-bad-pair says), the rectangles and the pixel tables.
SkinTrainingInput load_input(const TrainSkinArguments& a, std::vector<fs::path>& unpaired) {
  SkinTrainingInput input;
  if (!a.images.empty()) {
    const SkinPairing pairing =
        pair_skin_photos({a.images.begin(), a.images.end()}, {a.masks.begin(), a.masks.end()});
    input.pairs = pairing.pairs;
    unpaired = pairing.unpaired;
  }
  for (const fs::path& p : unpaired) {
    const std::string msg = p.string() + ": no mask " + p.stem().string() + ".png or " +
                            p.stem().string() + "_gt.png in the --masks folders";
    if (a.options.on_bad_pair == BadPairPolicy::kStop)
      throw Error(msg + " [stopping: on-bad-pair = stop]");
    std::cerr << kProgram << ": skipping " << msg << "\n";
  }
  for (const std::string& r : a.rects) {
    const std::vector<SkinRect> rs = read_skin_rects(r);
    input.rects.insert(input.rects.end(), rs.begin(), rs.end());
  }
  for (const std::string& p : a.pixels) input.pixel_tables.push_back(read_skin_pixel_table(p));
  return input;
}

void print_cross_validation(std::ostream& os, const SkinCrossValidation& cv, int folds,
                            const SkinTrainingOptions& o) {
  os << folds << "-fold cross-validation by photo (seed " << o.seed
     << "; every photo scored once by a model that never saw it; pixels pooled):\n";
  for (const bool dilated : {false, true}) {
    os << (dilated ? " with one dilation:\n" : " per pixel (no dilation):\n");
    os << "  " << std::left << std::setw(36) << "method" << std::right
       << "    F1    TPR    FPR   prec.\n";
    for (const SkinMethodScore& s : cv.scores)
      print_rates_row(os, s.name, dilated ? s.dilated : s.pixels);
  }
  for (const SkinMethodScore& s : cv.scores) {
    os << "  " << s.name << ": " << s.detail.substr(0, s.detail.find(" > "));
    if (s.auc >= 0) os << ", mean ROC AUC " << fixed(s.auc, 3);
    os << "\n";
  }
  os << "  trained model per fold: F1";
  for (double f : cv.fold_f1) os << " " << fixed(f, 3);
  os << "; best possible";
  for (double f : cv.fold_oracle_f1) os << " " << fixed(f, 3);
  os << "; thresholds";
  for (double t : cv.fold_thresholds) os << " " << fixed(t, 3);
  os << "\n\n";
}

// The split, the model and its threshold, the validation table.
void print_training_summary(std::ostream& os, const SkinTrainingInput& input,
                            const SkinTrainingResult& res, const SkinTrainingOptions& o,
                            std::size_t unpaired) {
  const SkinModel& m = res.model;
  os << "photos: " << input.pairs.size() << " pairs, " << res.skipped.size() + unpaired
     << " skipped; split (seed " << o.seed << "): ";
  if (o.threshold_folds >= 2)
    os << res.train_photos.size() + res.validation_photos.size() << " train (threshold by "
       << o.threshold_folds << "-fold cross-validation over them), " << res.test_photos.size()
       << " test\n";
  else
    os << res.train_photos.size() << " train, " << res.validation_photos.size() << " validation, "
       << res.test_photos.size() << " test\n";
  if (!input.rects.empty()) os << "rects: " << input.rects.size() << "\n";
  if (!input.pixel_tables.empty()) os << "pixel rows: " << m.training.pixel_rows << "\n";
  os << "model: " << to_string(m.color_space) << " " << m.bins[0] << "x" << m.bins[1] << "x"
     << m.bins[2] << ", " << to_string(m.decision) << ", threshold " << fixed(m.threshold, 3)
     << " (log-likelihood ratio; "
     << (m.training.validation_f1 < 0 ? "no validation data: the default 0"
         : o.threshold_rule == SkinThresholdRule::kTargetFpr
             ? "FPR <= " + fixed(o.target_fpr, 3) + " on held-out photos"
         : o.threshold_folds >= 2 ? (o.threshold_rule == SkinThresholdRule::kMedianOfFolds
                                         ? std::string("median of the folds' best-F1 thresholds")
                                         : std::string("best F1 of the pooled out-of-fold pixels"))
                                  : std::string("best F1 on the validation photos"))
     << "), smoothing " << o.smoothing_sigma << ", pseudo-count " << o.pseudo_count
     << (m.gray_world ? ", gray-world" : "") << (m.rule_gate ? ", AND rule-based" : "") << "\n";
  os << "augmentation: " << m.training.augmentation << "\n";
  os << "counts: " << static_cast<long long>(m.training.skin_pixels) << " skin, "
     << static_cast<long long>(m.training.nonskin_pixels) << " non-skin samples"
     << (o.refit && o.threshold_folds < 2 && !res.validation_photos.empty()
             ? " (validation photos added after choosing the threshold)"
             : "")
     << "\n";
  if (m.training.validation_f1 >= 0)
    os << "validation at the threshold: F1 " << fixed(m.training.validation_f1, 3) << ", TPR "
       << fixed(m.training.validation_tpr, 3) << ", FPR " << fixed(m.training.validation_fpr, 3)
       << ", precision " << fixed(m.training.validation_precision, 3) << "\n";
  if (!res.validation_table.empty()) {
    os << "\nvalidation (" << o.threshold_folds
       << "-fold cross-validation over the non-test photos) over thresholds:\n";
    os << "  threshold     F1    TPR    FPR   prec.\n";
    for (const SkinRocPoint& p : res.validation_table)
      os << "  " << std::setw(8) << fixed(p.threshold, 3)
         << (p.threshold == m.threshold ? "*" : " ") << " " << fixed(p.rates.f1(), 3) << "  "
         << fixed(p.rates.tpr(), 3) << "  " << fixed(p.rates.fpr(), 3) << "  "
         << fixed(p.rates.precision(), 3) << "\n";
  }
  if (res.report_split == "none")
    os << "\nno test split (--test-share 0): every photo trained the model; run with --folds K "
          "for an honest evaluation\n";
}

// The held-back photos' scores of every method, per pixel and dilated, and the threshold table.
void print_evaluation(std::ostream& os, const SkinTrainingResult& res,
                      const SkinTrainingOptions& o) {
  const SkinModel& m = res.model;
  const size_t n =
      res.report_split == "test" ? res.test_photos.size() : res.validation_photos.size();
  os << "\nevaluation on the " << res.report_split << " split (" << n << " photos, pixels pooled"
     << (res.report_split == "validation" ? "; the thresholds were chosen on it: optimistic" : "")
     << "):\n";
  for (const bool dilated : {false, true}) {
    os << (dilated ? "\n with one " + std::to_string(o.dilation_size) + "x" +
                         std::to_string(o.dilation_size) + " dilation (`headloc skin --dilate`):\n"
                   : " per pixel (no dilation):\n");
    os << "  " << std::left << std::setw(36) << "method" << std::right
       << "    F1    TPR    FPR   prec.\n";
    for (const SkinMethodScore& s : res.scores)
      print_rates_row(os, s.name, dilated ? s.dilated : s.pixels);
  }
  os << "\n";
  for (const SkinMethodScore& s : res.scores) {
    os << "  " << s.name << ": " << s.detail;
    if (s.auc >= 0) os << ", ROC AUC " << fixed(s.auc, 3);
    os << "\n";
  }
  if (!res.threshold_table.empty()) {
    os << "\ntrained model over thresholds (" << res.report_split << " split, no dilation):\n";
    os << "  threshold     F1    TPR    FPR   prec.\n";
    for (const SkinRocPoint& p : res.threshold_table)
      os << "  " << std::setw(8) << fixed(p.threshold, 3)
         << (p.threshold == m.threshold ? "*" : " ") << " " << fixed(p.rates.f1(), 3) << "  "
         << fixed(p.rates.tpr(), 3) << "  " << fixed(p.rates.fpr(), 3) << "  "
         << fixed(p.rates.precision(), 3) << "\n";
    os << "  (* = the model's threshold)\n";
  }
}

// The ROC curve of the trained model (and the seed's), with the rule-based point.
void write_roc_plot(std::ostream& os, const SkinTrainingResult& res, const SkinTrainingOptions& o,
                    const std::string& plot) {
  if (res.roc.empty())
    throw Error("--plot: no ROC to draw (no held-back photos, or a non-empty-bucket model)");
  std::vector<SkinRocCurve> curves{{"trained model", res.roc, cv::Scalar(200, 80, 0)}};
  if (!res.seed_roc.empty())
    curves.push_back({"seed 25^3 normalized RGB", res.seed_roc, cv::Scalar(0, 140, 255)});
  std::vector<SkinRocMark> marks;
  if (!res.scores.empty())
    marks.push_back(
        {"trained model at its threshold", res.scores.front().pixels, cv::Scalar(200, 80, 0)});
  if (o.baselines)
    marks.push_back({"rule-based classifier", res.rule_point, cv::Scalar(0, 0, 220)});
  save_image(plot, draw_roc(curves, marks));
  os << "wrote " << plot << "\n";
}

int run(int argc, char** argv) {
  const std::optional<TrainSkinArguments> args = parse_arguments(argc, argv);
  if (!args) return 0;
  const SkinTrainingOptions& o = args->options;
  std::vector<fs::path> unpaired;
  const SkinTrainingInput input = load_input(*args, unpaired);
  Progress progress;
  SkinProgressFn fn;
  if (!args->quiet) fn = [&](const SkinProgress& p) { progress(p); };
  if (args->folds != 0) {
    const SkinCrossValidation cv = cross_validate_skin_model(input, o, args->folds, fn);
    progress.finish();
    print_cross_validation(std::cout, cv, args->folds, o);
  }
  const SkinTrainingResult res = train_skin_model(input, o, fn);
  progress.finish();
  for (const std::string& s : res.skipped) std::cerr << kProgram << ": skipping " << s << "\n";
  write_skin_model(res.model, args->out);
  std::ostream& os = std::cout;
  print_training_summary(os, input, res, o, unpaired.size());
  if (!res.scores.empty()) print_evaluation(os, res, o);
  os << "timing: load " << fixed(res.load_ms / 1000, 3) << " s, count "
     << fixed(res.count_ms / 1000, 3) << " s, evaluate " << fixed(res.evaluate_ms / 1000, 3)
     << " s\n";
  os << "wrote " << args->out << "\n";
  if (!args->plot.empty()) write_roc_plot(os, res, o, args->plot);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  return headloc::app::run_main(kProgram, [&] { return run(argc, argv); });
}
