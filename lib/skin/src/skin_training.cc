// Counting, evaluation and the trainer.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <ctime>
#include <iomanip>
#include <map>
#include <numeric>
#include <optional>
#include <random>
#include <sstream>

#include "channel_tables.h"
#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/core/image_io.h"
#include "headloc/core/stats.h"
#include "headloc/core/timer.h"
#include "headloc/skin/skin_training.h"

namespace headloc {
namespace {

constexpr int kMaxEvalLutBits = 7;  // cell counts of 2^21 doubles; 8 bits would need 256 MiB

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

int bucket_of(const std::array<int, 3>& bins, const std::array<double, 3>& c) {
  int idx = 0;
  for (int a = 0; a < 3; ++a)
    idx = idx * bins[a] + std::clamp(static_cast<int>(c[a] * bins[a]), 0, bins[a] - 1);
  return idx;
}

// Deterministic on every platform (std::shuffle's algorithm is not specified).
void shuffle_indices(std::vector<size_t>& v, std::mt19937_64& rng) {
  for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[rng() % i]);
}

SkinModel model_from(const SkinHistogram& h, const SkinTrainingOptions& o) {
  SkinModel m;
  m.color_space = o.color_space;
  m.bins = o.bins;
  m.decision = o.decision;
  m.smoothing_sigma = o.smoothing_sigma;
  m.pseudo_count = o.pseudo_count;
  m.gray_world = o.gray_world;
  m.rule_gate = o.rule_gate;
  m.skin_counts = h.skin();
  m.nonskin_counts = h.nonskin();
  return m;
}

std::string describe_model(const SkinModel& m) {
  std::ostringstream os;
  os << to_string(m.color_space) << " " << m.bins[0] << "x" << m.bins[1] << "x" << m.bins[2] << ", "
     << to_string(m.decision);
  if (m.decision == SkinDecision::kLikelihoodRatio)
    os << " > " << fixed(m.threshold, 3) << ", smoothing " << fixed(m.smoothing_sigma, 2)
       << ", pseudo-count " << fixed(m.pseudo_count, 2);
  if (m.gray_world) os << ", gray-world";
  if (m.rule_gate) os << ", AND rule-based";
  return os.str();
}

}  // namespace

SkinRates& SkinRates::operator+=(const SkinRates& o) {
  tp += o.tp;
  fp += o.fp;
  tn += o.tn;
  fn += o.fn;
  return *this;
}

// ---------------------------------------------------------------------------------------------
void SkinPhotometricChange::validate() const {
  require_option(exposure >= 0.01 && exposure <= 10, "exposure", std::to_string(exposure),
                 "0.01..10");
  require_option(gamma >= 0.3 && gamma <= 3, "gamma", std::to_string(gamma), "0.3..3");
  for (size_t c = 0; c < 3; ++c)
    require_option(white_balance_bgr[c] >= 0.2 && white_balance_bgr[c] <= 5,
                   "white_balance_bgr[" + std::to_string(c) + "]",
                   std::to_string(white_balance_bgr[c]), "0.2..5");
}

void SkinAugmentation::validate() const {
  require_option(stride >= 1 && stride <= 16, "augmentation.stride", std::to_string(stride),
                 "1..16");
  for (size_t i = 0; i < changes.size(); ++i) {
    try {
      changes[i].validate();
    } catch (const OptionError& e) {
      throw OptionError("augmentation.changes[" + std::to_string(i) + "]: " + e.what());
    }
  }
}

SkinAugmentation default_skin_augmentation() {
  SkinAugmentation a;
  const std::array<std::array<double, 3>, 3> balances = {
      {{1, 1, 1}, {0.75, 1, 1.25}, {1.3, 1, 0.8}}};  // neutral, warm, cool (B, G, R)
  for (const double e : {0.1, 0.3, 0.6, 1.0, 1.8})
    for (const auto& wb : balances) {
      if (e == 1.0 && wb[0] == 1.0) continue;  // the photo itself
      SkinPhotometricChange c;
      c.exposure = e;
      c.white_balance_bgr = wb;
      a.changes.push_back(c);
    }
  for (const double g : {0.8, 1.25}) {
    SkinPhotometricChange c;
    c.gamma = g;
    a.changes.push_back(c);
  }
  a.stride = 2;
  return a;
}

std::string describe(const SkinAugmentation& a) {
  if (a.changes.empty()) return "none";
  double e0 = 1e9, e1 = 0, g0 = 1e9, g1 = 0;
  for (const SkinPhotometricChange& c : a.changes) {
    e0 = std::min(e0, c.exposure);
    e1 = std::max(e1, c.exposure);
    g0 = std::min(g0, c.gamma);
    g1 = std::max(g1, c.gamma);
  }
  std::ostringstream os;
  os << a.changes.size() << " photometric changes (linear exposure " << e0 << ".." << e1
     << ", gamma " << g0 << ".." << g1 << ", white balance), stride " << a.stride;
  return os.str();
}

std::array<uint8_t, 256> photometric_table(const SkinPhotometricChange& ch, int c) {
  constexpr double kGamma = 2.2;
  std::array<uint8_t, 256> t{};
  const double gain = ch.exposure * ch.white_balance_bgr[static_cast<size_t>(c)];
  for (int v = 0; v < 256; ++v) {
    const double lin = std::pow(v / 255.0, kGamma * ch.gamma) * gain;
    const double out = 255.0 * std::pow(std::clamp(lin, 0.0, 1.0), 1.0 / kGamma);
    t[static_cast<size_t>(v)] = static_cast<uint8_t>(std::clamp(std::lround(out), 0L, 255L));
  }
  return t;
}

cv::Mat apply_photometric_change(const cv::Mat& bgr, const SkinPhotometricChange& change) {
  if (bgr.type() != CV_8UC3) throw Error("photometric change: expected BGR, got " + describe(bgr));
  cv::Mat lut(1, 256, CV_8UC3);
  for (int c = 0; c < 3; ++c) {
    const std::array<uint8_t, 256> t = photometric_table(change, c);
    for (int v = 0; v < 256; ++v) lut.at<cv::Vec3b>(0, v)[c] = t[static_cast<size_t>(v)];
  }
  cv::Mat out;
  cv::LUT(bgr, lut, out);
  return out;
}

SkinHistogram::SkinHistogram(SkinColorSpace space, const std::array<int, 3>& bins,
                             SkinAugmentation augmentation)
    : space_(space), bins_(bins), augmentation_(std::move(augmentation)) {
  for (int i = 0; i < 3; ++i)
    require_option(bins[static_cast<size_t>(i)] >= 2 && bins[static_cast<size_t>(i)] <= 256,
                   "bins[" + std::to_string(i) + "]", std::to_string(bins[static_cast<size_t>(i)]),
                   "2..256");
  augmentation_.validate();
  const size_t n =
      static_cast<size_t>(bins[0]) * static_cast<size_t>(bins[1]) * static_cast<size_t>(bins[2]);
  skin_.assign(n, 0);
  nonskin_.assign(n, 0);
}

void SkinHistogram::count_pixels(const cv::Mat& bgr, const cv::Mat& skin_mask,
                                 const std::array<std::array<uint8_t, 256>, 3>& value, int stride,
                                 int x0, int y0) {
  for (int y = y0; y < bgr.rows; y += stride) {
    const uint8_t* p = bgr.ptr<uint8_t>(y);
    const uint8_t* s = skin_mask.ptr<uint8_t>(y);
    for (int x = x0; x < bgr.cols; x += stride) {
      const int i =
          bucket_of(bins_, skin_color_coords(space_, value[0][p[3 * x]], value[1][p[3 * x + 1]],
                                             value[2][p[3 * x + 2]]));
      (s[x] ? skin_ : nonskin_)[static_cast<size_t>(i)] += 1;
    }
  }
}

void SkinHistogram::add_photo(const cv::Mat& bgr, const cv::Mat& skin_mask, bool gray_world) {
  if (bgr.type() != CV_8UC3 || skin_mask.type() != CV_8UC1 || bgr.size() != skin_mask.size())
    throw Error("skin histogram: expected a BGR photo and a same-size 8-bit mask, got " +
                describe(bgr) + " and " + describe(skin_mask));
  const ChannelGains gains = gray_world ? gray_world_gains(bgr) : ChannelGains{};
  skin_detail::ChannelTables t;
  skin_detail::make_channel_tables(gains, 8, t);
  count_pixels(bgr, skin_mask, t.value, 1, 0, 0);
  const int stride = augmentation_.stride;
  for (size_t k = 0; k < augmentation_.changes.size(); ++k) {
    std::array<std::array<uint8_t, 256>, 3> value{};
    for (int c = 0; c < 3; ++c) {
      const std::array<uint8_t, 256> change = photometric_table(augmentation_.changes[k], c);
      for (int v = 0; v < 256; ++v)
        value[static_cast<size_t>(c)][static_cast<size_t>(v)] =
            change[t.value[static_cast<size_t>(c)][static_cast<size_t>(v)]];
    }
    const int i = static_cast<int>(k);
    count_pixels(bgr, skin_mask, value, stride, i % stride, (i / stride) % stride);
  }
}

void SkinHistogram::add_region(const cv::Mat& bgr, const cv::Rect& rect, bool skin,
                               bool gray_world) {
  const cv::Mat mask(bgr.size(), CV_8UC1, cv::Scalar(skin ? 255 : 0));
  add_photo(bgr(rect), mask(rect), gray_world);
}

void SkinHistogram::add_pixel(const cv::Vec3b& bgr, bool skin, double weight) {
  const int i = bucket_of(bins_, skin_color_coords(space_, bgr[0], bgr[1], bgr[2]));
  (skin ? skin_ : nonskin_)[static_cast<size_t>(i)] += weight;
}

void SkinHistogram::add(const SkinHistogram& other) {
  if (other.space_ != space_ || other.bins_ != bins_)
    throw Error("skin histogram: cannot add histograms of different spaces or bins");
  for (size_t i = 0; i < skin_.size(); ++i) {
    skin_[i] += other.skin_[i];
    nonskin_[i] += other.nonskin_[i];
  }
}

double SkinHistogram::skin_total() const {
  return std::accumulate(skin_.begin(), skin_.end(), 0.0);
}
double SkinHistogram::nonskin_total() const {
  return std::accumulate(nonskin_.begin(), nonskin_.end(), 0.0);
}

// ---------------------------------------------------------------------------------------------
SkinCellCounts::SkinCellCounts(int lut_bits, bool gray_world)
    : lut_bits_(lut_bits), gray_world_(gray_world) {
  require_option(lut_bits >= 5 && lut_bits <= kMaxEvalLutBits, "lut_bits", std::to_string(lut_bits),
                 "5..7 for evaluation");
  const size_t n = size_t{1} << (3 * lut_bits);
  skin_.assign(n, 0);
  nonskin_.assign(n, 0);
}

void SkinCellCounts::add_photo(const cv::Mat& bgr, const cv::Mat& skin_mask) {
  if (bgr.type() != CV_8UC3 || skin_mask.type() != CV_8UC1 || bgr.size() != skin_mask.size())
    throw Error("skin evaluation: expected a BGR photo and a same-size 8-bit mask, got " +
                describe(bgr) + " and " + describe(skin_mask));
  const ChannelGains gains = gray_world_ ? gray_world_gains(bgr) : ChannelGains{};
  skin_detail::ChannelTables t;
  skin_detail::make_channel_tables(gains, lut_bits_, t);
  for (int y = 0; y < bgr.rows; ++y) {
    const uint8_t* p = bgr.ptr<uint8_t>(y);
    const uint8_t* s = skin_mask.ptr<uint8_t>(y);
    for (int x = 0; x < bgr.cols; ++x) {
      const uint32_t i = t.index[0][p[3 * x]] | t.index[1][p[3 * x + 1]] | t.index[2][p[3 * x + 2]];
      (s[x] ? skin_ : nonskin_)[i] += 1;
    }
  }
}

SkinRates rates_at(const SkinCellCounts& counts, const std::vector<float>& cell_scores,
                   double threshold) {
  if (cell_scores.size() != counts.skin().size())
    throw Error("skin evaluation: " + std::to_string(cell_scores.size()) + " scores for " +
                std::to_string(counts.skin().size()) + " cells");
  SkinRates r;
  for (size_t i = 0; i < cell_scores.size(); ++i) {
    if (static_cast<double>(cell_scores[i]) > threshold) {
      r.tp += counts.skin()[i];
      r.fp += counts.nonskin()[i];
    } else {
      r.fn += counts.skin()[i];
      r.tn += counts.nonskin()[i];
    }
  }
  return r;
}

std::vector<SkinRocPoint> roc_curve(const SkinCellCounts& counts,
                                    const std::vector<float>& cell_scores) {
  if (cell_scores.size() != counts.skin().size())
    throw Error("skin evaluation: score and cell counts differ in size");
  std::vector<uint32_t> cells;
  double skin_total = 0, nonskin_total = 0;
  for (size_t i = 0; i < cell_scores.size(); ++i) {
    skin_total += counts.skin()[i];
    nonskin_total += counts.nonskin()[i];
    if (counts.skin()[i] > 0 || counts.nonskin()[i] > 0) cells.push_back(static_cast<uint32_t>(i));
  }
  std::sort(cells.begin(), cells.end(),
            [&](uint32_t a, uint32_t b) { return cell_scores[a] > cell_scores[b]; });
  std::vector<SkinRocPoint> roc;
  SkinRates r;
  r.fn = skin_total;
  r.tn = nonskin_total;
  for (size_t k = 0; k < cells.size();) {
    const float s = cell_scores[cells[k]];
    while (k < cells.size() && cell_scores[cells[k]] == s) {
      r.tp += counts.skin()[cells[k]];
      r.fn -= counts.skin()[cells[k]];
      r.fp += counts.nonskin()[cells[k]];
      r.tn -= counts.nonskin()[cells[k]];
      ++k;
    }
    const double next = k < cells.size() ? static_cast<double>(cell_scores[cells[k]])
                                         : static_cast<double>(s) - 1.0;
    roc.push_back({(static_cast<double>(s) + next) / 2, r});
  }
  return roc;
}

SkinRocPoint best_f1(const std::vector<SkinRocPoint>& roc) {
  SkinRocPoint best;
  double f = -1;
  for (const SkinRocPoint& p : roc)
    if (p.rates.f1() > f) {
      f = p.rates.f1();
      best = p;
    }
  return best;
}

double roc_auc(const std::vector<SkinRocPoint>& roc) {
  double area = 0, x0 = 0, y0 = 0;
  for (const SkinRocPoint& p : roc) {
    area += (p.rates.fpr() - x0) * (p.rates.tpr() + y0) / 2;
    x0 = p.rates.fpr();
    y0 = p.rates.tpr();
  }
  area += (1 - x0) * (1 + y0) / 2;
  return area;
}

SkinRates evaluate_classifier(const SkinClassifier& classifier,
                              const std::vector<const SkinPhoto*>& photos) {
  SkinRates r;
  cv::Mat mask;
  for (const SkinPhoto* p : photos) {
    classifier.classify(p->bgr, mask);
    for (int y = 0; y < mask.rows; ++y) {
      const uint8_t* m = mask.ptr<uint8_t>(y);
      const uint8_t* g = p->skin.ptr<uint8_t>(y);
      for (int x = 0; x < mask.cols; ++x) {
        const bool pred = m[x] != 0, truth = g[x] != 0;
        if (pred && truth)
          r.tp += 1;
        else if (pred)
          r.fp += 1;
        else if (truth)
          r.fn += 1;
        else
          r.tn += 1;
      }
    }
  }
  return r;
}

// ---------------------------------------------------------------------------------------------
void SkinTrainingOptions::validate() const {
  for (size_t i = 0; i < 3; ++i)
    require_option(bins[i] >= 2 && bins[i] <= 256, "bins[" + std::to_string(i) + "]",
                   std::to_string(bins[i]), "2..256");
  require_option(smoothing_sigma >= 0 && smoothing_sigma <= 16, "smoothing_sigma",
                 std::to_string(smoothing_sigma), "0..16 buckets");
  require_option(pseudo_count >= 0 && std::isfinite(pseudo_count), "pseudo_count",
                 std::to_string(pseudo_count), ">= 0");
  require_option(
      decision == SkinDecision::kNonEmptyBucket || pseudo_count > 0 || smoothing_sigma > 0,
      "pseudo_count", std::to_string(pseudo_count),
      "> 0 (or smoothing_sigma > 0) for the likelihood ratio");
  require_option(validation_share >= 0 && validation_share <= 0.9, "validation_share",
                 std::to_string(validation_share), "0..0.9");
  require_option(test_share >= 0 && test_share <= 0.9, "test_share", std::to_string(test_share),
                 "0..0.9");
  require_option(validation_share + test_share < 1, "validation_share + test_share",
                 std::to_string(validation_share + test_share), "< 1");
  require_option(threshold_folds == 0 || (threshold_folds >= 2 && threshold_folds <= 50),
                 "threshold_folds", std::to_string(threshold_folds), "0 or 2..50");
  require_option(lut_bits >= 5 && lut_bits <= kMaxEvalLutBits, "lut_bits", std::to_string(lut_bits),
                 "5..7");
  require_option(target_fpr >= 0 && target_fpr <= 1, "target_fpr", std::to_string(target_fpr),
                 "0..1");
  augmentation.validate();
  require_option(dilation_size >= 3 && dilation_size <= 31 && dilation_size % 2 == 1,
                 "dilation_size", std::to_string(dilation_size), "an odd number 3..31");
  mask.validate();
}

std::string to_string(SkinThresholdRule rule) {
  switch (rule) {
    case SkinThresholdRule::kPooledBestF1:
      return "pooled";
    case SkinThresholdRule::kMedianOfFolds:
      return "median-of-folds";
    case SkinThresholdRule::kTargetFpr:
      return "target-fpr";
  }
  return "?";
}

SkinThresholdRule parse_skin_threshold_rule(const std::string& text) {
  for (const SkinThresholdRule r :
       {SkinThresholdRule::kPooledBestF1, SkinThresholdRule::kMedianOfFolds,
        SkinThresholdRule::kTargetFpr})
    if (text == to_string(r)) return r;
  throw OptionError("threshold rule = '" + text +
                    "': expected median-of-folds, pooled or target-fpr");
}

SkinTrainingOptions default_skin_training_options() { return SkinTrainingOptions{}; }

SkinTrainingOptions seed_skin_training_options() {
  SkinTrainingOptions o;
  o.color_space = SkinColorSpace::kNormalizedRgb;
  o.bins = {25, 25, 25};
  o.smoothing_sigma = 0;
  o.pseudo_count = 0.5;
  o.gray_world = false;
  o.rule_gate = false;
  o.augmentation = {};
  return o;
}

SkinTrainingOptions rule_gated_skin_training_options() {
  SkinTrainingOptions o;
  o.rule_gate = true;
  o.augmentation = {};
  o.threshold_rule = SkinThresholdRule::kMedianOfFolds;
  return o;
}

namespace {

struct Split {
  std::vector<const SkinPhoto*> train, validation, test;
};

Split split_photos(const std::vector<SkinPhoto>& photos, const SkinTrainingOptions& o) {
  Split s;
  std::mt19937_64 rng(o.seed);
  int groups = 0;
  for (const SkinPhoto& p : photos) groups = std::max(groups, p.group + 1);
  for (int g = 0; g < groups; ++g) {
    std::vector<size_t> idx;
    for (size_t i = 0; i < photos.size(); ++i)
      if (photos[i].group == g) idx.push_back(i);
    if (idx.empty()) continue;
    shuffle_indices(idx, rng);
    const size_t n = idx.size();
    size_t n_test = static_cast<size_t>(std::lround(o.test_share * static_cast<double>(n)));
    size_t n_val = static_cast<size_t>(std::lround(o.validation_share * static_cast<double>(n)));
    while (n_test + n_val >= n && (n_test > 0 || n_val > 0)) {  // keep one photo to train on
      if (n_test >= n_val && n_test > 0)
        --n_test;
      else
        --n_val;
    }
    for (size_t k = 0; k < n; ++k) {
      const SkinPhoto* p = &photos[idx[k]];
      if (k < n_test)
        s.test.push_back(p);
      else if (k < n_test + n_val)
        s.validation.push_back(p);
      else
        s.train.push_back(p);
    }
  }
  auto by_name = [](const SkinPhoto* a, const SkinPhoto* b) {
    return a->group != b->group ? a->group < b->group : a->name < b->name;
  };
  std::sort(s.train.begin(), s.train.end(), by_name);
  std::sort(s.validation.begin(), s.validation.end(), by_name);
  std::sort(s.test.begin(), s.test.end(), by_name);
  return s;
}

// Counts of everything the model trains on except photos (rects, pixel tables).
struct ExtraData {
  std::vector<std::pair<cv::Mat, SkinRect>> rects;  // photo (loaded once per file) and rect
  const std::vector<SkinPixelTable>* tables = nullptr;
  std::vector<std::vector<char>> table_is_validation;  // per table, per row
};

SkinHistogram count(const std::vector<const SkinPhoto*>& photos, const ExtraData& extra,
                    bool include_validation_rows, SkinColorSpace space,
                    const std::array<int, 3>& bins, bool gray_world,
                    const SkinAugmentation& augmentation, const SkinProgressFn& progress) {
  SkinHistogram h(space, bins, augmentation);
  int done = 0;
  for (const SkinPhoto* p : photos) {
    if (progress) progress({"counting", done, static_cast<int>(photos.size()), p->name});
    h.add_photo(p->bgr, p->skin, gray_world);
    ++done;
  }
  for (const auto& [bgr, r] : extra.rects) h.add_region(bgr, r.rect, r.skin, gray_world);
  if (extra.tables != nullptr)
    for (size_t t = 0; t < extra.tables->size(); ++t) {
      const SkinPixelTable& table = (*extra.tables)[t];
      for (size_t i = 0; i < table.bgr.size(); ++i)
        if (include_validation_rows || !extra.table_is_validation[t][i])
          h.add_pixel(table.bgr[i], table.skin[i] != 0);
    }
  return h;
}

SkinCellCounts cell_counts(const std::vector<const SkinPhoto*>& photos, const ExtraData& extra,
                           int lut_bits, bool gray_world) {
  SkinCellCounts c(lut_bits, gray_world);
  for (const SkinPhoto* p : photos) c.add_photo(p->bgr, p->skin);
  if (photos.empty() && extra.tables != nullptr) {
    // Pixel tables only: the validation rows stand in for photos.
    for (size_t t = 0; t < extra.tables->size(); ++t) {
      const SkinPixelTable& table = (*extra.tables)[t];
      for (size_t i = 0; i < table.bgr.size(); ++i) {
        if (!extra.table_is_validation[t][i]) continue;
        const cv::Mat px(1, 1, CV_8UC3,
                         cv::Scalar(table.bgr[i][0], table.bgr[i][1], table.bgr[i][2]));
        const cv::Mat sk(1, 1, CV_8UC1, cv::Scalar(table.skin[i] ? 255 : 0));
        c.add_photo(px, sk);
      }
    }
  }
  return c;
}

// Trains one histogram model: counts the training part, picks the threshold on the validation
// part, optionally refits. Returns the model for the report split (the refit one only when the
// report split is a separate test split) and the final model.
struct Fitted {
  SkinModel final_model;
  SkinModel report_model;
  SkinRocPoint validation_point;
  bool has_validation = false;
  std::vector<SkinRocPoint> validation_table;  // rates on the validation data over thresholds
};

// Threshold by inner cross-validation: the training and validation photos are dealt to
// threshold_folds folds; every photo is scored by the model counted from the other folds (plus
// rects and pixel tables); the pooled out-of-fold scores pick the best-F1 threshold. The model
// itself is counted from all of them.
constexpr double kScoreBinWidth = 0.01;  // log-likelihood-ratio resolution of the threshold
constexpr double kScoreRange = 40;       // scores are clamped to +-kScoreRange

// Rates of the rule "score > t" from per-bin skin and non-skin counts (bin b holds scores
// b * kScoreBinWidth - kScoreRange).
SkinRates rates_above(const std::vector<double>& skin_at, const std::vector<double>& nonskin_at,
                      double t) {
  SkinRates rt;
  for (std::size_t b = 0; b < skin_at.size(); ++b) {
    if (static_cast<double>(b) * kScoreBinWidth - kScoreRange > t) {
      rt.tp += skin_at[b];
      rt.fp += nonskin_at[b];
    } else {
      rt.fn += skin_at[b];
      rt.tn += nonskin_at[b];
    }
  }
  return rt;
}

// Deals the photos to k folds, each group (a source's photos) shuffled and dealt in turn.
std::vector<int> deal_folds(const std::vector<const SkinPhoto*>& pool, int k, std::uint64_t seed) {
  std::vector<int> fold_of(pool.size(), 0);
  std::mt19937_64 rng(seed);
  int groups = 0;
  for (const SkinPhoto* p : pool) groups = std::max(groups, p->group + 1);
  int dealt = 0;
  for (int g = 0; g < groups; ++g) {
    std::vector<size_t> idx;
    for (size_t i = 0; i < pool.size(); ++i)
      if (pool[i]->group == g) idx.push_back(i);
    shuffle_indices(idx, rng);
    for (size_t i : idx) fold_of[i] = (dealt++) % k;
  }
  return fold_of;
}

// The threshold of the best F1 over per-bin skin and non-skin counts (a bin's lower edge minus a
// hair, so that every score in the bin passes "score > threshold"), swept from the highest bin
// down; the empty bins are skipped. With no skin at all the point stays at {0, all negatives}.
SkinRocPoint best_f1_point(const std::vector<double>& skin_at,
                           const std::vector<double>& nonskin_at) {
  SkinRates r;
  r.fn = std::accumulate(skin_at.begin(), skin_at.end(), 0.0);
  r.tn = std::accumulate(nonskin_at.begin(), nonskin_at.end(), 0.0);
  SkinRocPoint point;
  double best = -1;
  for (int b = static_cast<int>(skin_at.size()) - 1; b >= 0; --b) {
    const size_t ub = static_cast<size_t>(b);
    if (skin_at[ub] == 0 && nonskin_at[ub] == 0) continue;
    r.tp += skin_at[ub];
    r.fn -= skin_at[ub];
    r.fp += nonskin_at[ub];
    r.tn -= nonskin_at[ub];
    if (r.f1() > best) {
      best = r.f1();
      point = {b * kScoreBinWidth - kScoreRange - 1e-6, r};
    }
  }
  return point;
}

// The lowest threshold whose false-positive rate stays within target_fpr (the threshold lowered
// bin by bin while it does; kScoreRange, nothing passes, when even the top bin exceeds it).
SkinRocPoint target_fpr_point(const std::vector<double>& skin_at,
                              const std::vector<double>& nonskin_at, double target_fpr) {
  SkinRates rt;
  rt.fn = std::accumulate(skin_at.begin(), skin_at.end(), 0.0);
  rt.tn = std::accumulate(nonskin_at.begin(), nonskin_at.end(), 0.0);
  SkinRocPoint point{kScoreRange, rt};
  for (int b = static_cast<int>(skin_at.size()) - 1; b >= 0; --b) {
    const size_t ub = static_cast<size_t>(b);
    if (skin_at[ub] == 0 && nonskin_at[ub] == 0) continue;
    rt.tp += skin_at[ub];
    rt.fn -= skin_at[ub];
    rt.fp += nonskin_at[ub];
    rt.tn -= nonskin_at[ub];
    if (rt.fpr() > target_fpr) break;
    point = {b * kScoreBinWidth - kScoreRange - 1e-6, rt};
  }
  return point;
}

// One fold's own best-F1 threshold (the F1 of "score > t" on its held-out counts), or none when
// the fold holds no skin.
std::optional<double> fold_best_threshold(const std::vector<double>& fs_at,
                                          const std::vector<double>& fn_at) {
  const double fold_skin = std::accumulate(fs_at.begin(), fs_at.end(), 0.0);
  if (!(fold_skin > 0)) return std::nullopt;
  double tp = 0, fp = 0, best_f = -1, best_t = 0;
  for (int b = static_cast<int>(fs_at.size()) - 1; b >= 0; --b) {
    tp += fs_at[static_cast<size_t>(b)];
    fp += fn_at[static_cast<size_t>(b)];
    const double f1 = 2 * tp / (tp + fp + fold_skin);
    if (f1 > best_f) {
      best_f = f1;
      best_t = b * kScoreBinWidth - kScoreRange - 1e-6;
    }
  }
  return best_t;
}

Fitted fit_cv_threshold(const Split& split, const ExtraData& extra, const SkinTrainingOptions& o,
                        const SkinProgressFn& progress) {
  std::vector<const SkinPhoto*> pool = split.train;
  pool.insert(pool.end(), split.validation.begin(), split.validation.end());
  const int k = o.threshold_folds;
  const std::vector<int> fold_of = deal_folds(pool, k, o.seed + 17);
  SkinHistogram total =
      count({}, extra, true, o.color_space, o.bins, o.gray_world, o.augmentation, {});
  std::vector<SkinHistogram> per_fold(static_cast<size_t>(k),
                                      SkinHistogram(o.color_space, o.bins, o.augmentation));
  for (size_t i = 0; i < pool.size(); ++i) {
    if (progress)
      progress({"counting", static_cast<int>(i), static_cast<int>(pool.size()), pool[i]->name});
    per_fold[static_cast<size_t>(fold_of[i])].add_photo(pool[i]->bgr, pool[i]->skin, o.gray_world);
  }
  for (const SkinHistogram& h : per_fold) total.add(h);
  // Pooled out-of-fold counts per score bin, and each fold's own best threshold.
  const int nbins = static_cast<int>(2 * kScoreRange / kScoreBinWidth) + 1;
  std::vector<double> skin_at(static_cast<size_t>(nbins), 0),
      nonskin_at(static_cast<size_t>(nbins), 0);
  std::vector<double> fold_best;
  for (int f = 0; f < k; ++f) {
    std::vector<double> fs_at(static_cast<size_t>(nbins), 0), fn_at(static_cast<size_t>(nbins), 0);
    std::vector<const SkinPhoto*> held;
    for (size_t i = 0; i < pool.size(); ++i)
      if (fold_of[i] == f) held.push_back(pool[i]);
    if (held.empty()) continue;
    SkinModel m = model_from(total, o);
    const SkinHistogram& h = per_fold[static_cast<size_t>(f)];
    for (size_t b = 0; b < m.skin_counts.size(); ++b) {
      m.skin_counts[b] -= h.skin()[b];
      m.nonskin_counts[b] -= h.nonskin()[b];
    }
    const std::vector<float> scores = skin_lut_scores(m, o.lut_bits);
    const SkinCellCounts cc = cell_counts(held, ExtraData{}, o.lut_bits, o.gray_world);
    for (size_t c = 0; c < scores.size(); ++c) {
      if (cc.skin()[c] == 0 && cc.nonskin()[c] == 0) continue;
      const double sc = std::clamp(static_cast<double>(scores[c]), -kScoreRange, kScoreRange);
      const size_t bin = static_cast<size_t>(std::floor((sc + kScoreRange) / kScoreBinWidth));
      skin_at[bin] += cc.skin()[c];
      nonskin_at[bin] += cc.nonskin()[c];
      fs_at[bin] += cc.skin()[c];
      fn_at[bin] += cc.nonskin()[c];
    }
    if (const std::optional<double> t = fold_best_threshold(fs_at, fn_at)) fold_best.push_back(*t);
  }
  Fitted f;
  f.has_validation = std::accumulate(skin_at.begin(), skin_at.end(), 0.0) > 0;
  f.validation_point = best_f1_point(skin_at, nonskin_at);
  if (o.threshold_rule == SkinThresholdRule::kMedianOfFolds && !fold_best.empty()) {
    const double t = median(fold_best);
    f.validation_point = {t, rates_above(skin_at, nonskin_at, t)};
  }
  if (o.threshold_rule == SkinThresholdRule::kTargetFpr)
    f.validation_point = target_fpr_point(skin_at, nonskin_at, o.target_fpr);
  std::vector<double> ts = o.table_thresholds;
  ts.push_back(f.validation_point.threshold);
  std::sort(ts.begin(), ts.end());
  for (double t : ts) f.validation_table.push_back({t, rates_above(skin_at, nonskin_at, t)});
  f.final_model = model_from(total, o);
  f.final_model.threshold = f.has_validation ? f.validation_point.threshold : 0;
  f.report_model = f.final_model;
  return f;
}

Fitted fit(const Split& split, const ExtraData& extra, const SkinTrainingOptions& o,
           const SkinProgressFn& progress) {
  if (o.threshold_folds >= 2 && o.decision == SkinDecision::kLikelihoodRatio &&
      split.train.size() + split.validation.size() >= static_cast<size_t>(o.threshold_folds))
    return fit_cv_threshold(split, extra, o, progress);
  Fitted f;
  const SkinHistogram h_train = count(split.train, extra, false, o.color_space, o.bins,
                                      o.gray_world, o.augmentation, progress);
  SkinModel m = model_from(h_train, o);
  bool has_validation_rows = false;
  for (const auto& v : extra.table_is_validation)
    has_validation_rows |= std::any_of(v.begin(), v.end(), [](char c) { return c != 0; });
  f.has_validation = !split.validation.empty() ||
                     (split.validation.empty() && has_validation_rows && split.train.empty());
  if (o.decision == SkinDecision::kLikelihoodRatio) {
    m.validate();
    if (f.has_validation) {
      const SkinCellCounts vc = cell_counts(split.validation, extra, o.lut_bits, o.gray_world);
      const std::vector<SkinRocPoint> roc = roc_curve(vc, skin_lut_scores(m, o.lut_bits));
      f.validation_point = best_f1(roc);
      if (o.threshold_rule == SkinThresholdRule::kTargetFpr) {
        f.validation_point = {kScoreRange, SkinRates{}};
        for (const SkinRocPoint& p : roc) {
          if (p.rates.fpr() > o.target_fpr) break;
          f.validation_point = p;
        }
      }
      m.threshold = f.validation_point.threshold;
    }
  } else {
    m.threshold = 0;
    if (f.has_validation) {
      const SkinCellCounts vc = cell_counts(split.validation, extra, o.lut_bits, o.gray_world);
      f.validation_point = {0, rates_at(vc, skin_lut_scores(m, o.lut_bits), 0)};
    }
  }
  f.report_model = m;
  f.final_model = m;
  if (o.refit && f.has_validation) {
    SkinHistogram h_all = h_train;
    h_all.add(count(split.validation, ExtraData{{}, nullptr, {}}, false, o.color_space, o.bins,
                    o.gray_world, o.augmentation, {}));
    if (extra.tables != nullptr)
      for (size_t t = 0; t < extra.tables->size(); ++t)
        for (size_t i = 0; i < (*extra.tables)[t].bgr.size(); ++i)
          if (extra.table_is_validation[t][i])
            h_all.add_pixel((*extra.tables)[t].bgr[i], (*extra.tables)[t].skin[i] != 0);
    f.final_model.skin_counts = h_all.skin();
    f.final_model.nonskin_counts = h_all.nonskin();
    if (!split.test.empty()) f.report_model = f.final_model;
  }
  return f;
}

}  // namespace

namespace {

std::vector<SkinPhoto> load_photos(const SkinTrainingInput& input,
                                   const SkinTrainingOptions& options,
                                   const SkinProgressFn& progress,
                                   std::vector<std::string>& skipped) {
  std::vector<SkinPhoto> photos;
  photos.reserve(input.pairs.size());
  for (size_t i = 0; i < input.pairs.size(); ++i) {
    const SkinPhotoPair& pair = input.pairs[i];
    if (progress)
      progress({"loading", static_cast<int>(i), static_cast<int>(input.pairs.size()),
                pair.image.filename().string()});
    try {
      photos.push_back(load_skin_photo(pair, options.mask));
    } catch (const FileError& e) {
      if (options.on_bad_pair == BadPairPolicy::kStop)
        throw Error(std::string(e.what()) + " [stopping: on-bad-pair = stop]");
      skipped.push_back(e.what());
    }
  }
  return photos;
}

ExtraData load_extra(const SkinTrainingInput& input, size_t photo_count,
                     const SkinTrainingOptions& options) {
  ExtraData extra;
  std::map<std::filesystem::path, cv::Mat> loaded;
  for (const SkinRect& r : input.rects) {
    auto it = loaded.find(r.image);
    if (it == loaded.end())
      it = loaded.emplace(r.image, load_image(r.image, ImageMode::kColor)).first;
    const cv::Rect whole(0, 0, it->second.cols, it->second.rows);
    if ((r.rect & whole) != r.rect)
      throw FileError(r.image, "rectangle (line " + std::to_string(r.line) + ") " +
                                   std::to_string(r.rect.x) + " " + std::to_string(r.rect.y) + " " +
                                   std::to_string(r.rect.width) + " " +
                                   std::to_string(r.rect.height) + " is outside the " +
                                   describe(it->second) + " photo");
    extra.rects.emplace_back(it->second, r);
  }
  extra.tables = &input.pixel_tables;
  // Pixel-table rows are held back only when there is no photo at all.
  std::mt19937_64 rng(options.seed + 1);
  for (const SkinPixelTable& t : input.pixel_tables) {
    std::vector<char> v(t.bgr.size(), 0);
    if (photo_count == 0)
      for (char& c : v) c = static_cast<double>(rng() % 1000000) / 1e6 < options.validation_share;
    extra.table_is_validation.push_back(std::move(v));
  }
  return extra;
}

// Scores the trained model and the baselines on the report photos.
void report_on(const std::vector<const SkinPhoto*>& report, const Split& split,
               const ExtraData& extra, const SkinTrainingOptions& options, const SkinModel& trained,
               SkinTrainingResult& res, const SkinProgressFn& progress) {
  auto score_model = [&](const std::string& name, const SkinModel& m,
                         std::vector<SkinRocPoint>* roc_out) {
    if (progress) progress({"evaluating", 0, 1, name});
    SkinMethodScore sc;
    sc.name = name;
    sc.detail = describe_model(m);
    const SkinCellCounts cc = cell_counts(report, extra, options.lut_bits, m.gray_world);
    const std::vector<float> scores = skin_lut_scores(m, options.lut_bits);
    sc.pixels = rates_at(cc, scores, m.decision == SkinDecision::kNonEmptyBucket ? 0 : m.threshold);
    if (m.decision == SkinDecision::kLikelihoodRatio) {
      if (roc_out == &res.roc) {
        std::vector<double> ts = options.table_thresholds;
        ts.push_back(m.threshold);
        std::sort(ts.begin(), ts.end());
        ts.erase(std::unique(ts.begin(), ts.end()), ts.end());
        for (double t : ts) res.threshold_table.push_back({t, rates_at(cc, scores, t)});
      }
      std::vector<SkinRocPoint> roc = roc_curve(cc, scores);
      sc.auc = roc_auc(roc);
      if (roc_out) *roc_out = std::move(roc);
    }
    SkinClassifierOptions co;
    co.lut_bits = options.lut_bits;
    co.dilation_size = options.dilation_size;
    co.dilate = true;
    sc.dilated = evaluate_classifier(SkinClassifier(m, co), report);
    return sc;
  };
  res.scores.push_back(score_model("trained model", trained, &res.roc));
  if (!options.baselines) return;
  SkinTrainingOptions seed = seed_skin_training_options();
  seed.validation_share = options.validation_share;
  seed.test_share = options.test_share;
  seed.seed = options.seed;
  seed.refit = options.refit;
  seed.lut_bits = options.lut_bits;
  seed.threshold_folds = options.threshold_folds;  // the same threshold procedure as the model
  seed.threshold_rule = options.threshold_rule;
  const Fitted seed_lr = fit(split, extra, seed, {});
  res.scores.push_back(
      score_model("seed histogram + likelihood ratio", seed_lr.report_model, &res.seed_roc));
  seed.decision = SkinDecision::kNonEmptyBucket;
  const Fitted seed_rule = fit(split, extra, seed, {});
  res.scores.push_back(
      score_model("seed rule (non-empty bucket)", seed_rule.report_model, nullptr));
  for (const bool gw : {false, true}) {
    SkinClassifierOptions co;
    co.method = SkinMethod::kRule;
    co.gray_world = gw ? GrayWorldMode::kEveryFrame : GrayWorldMode::kOff;
    co.dilation_size = options.dilation_size;
    SkinMethodScore sc;
    sc.name = gw ? "rule-based + gray-world" : "rule-based";
    sc.detail = "R>95 G>40 B>20 max-min>15 |R-G|>15 R>G R>B";
    co.dilate = false;
    sc.pixels = evaluate_classifier(SkinClassifier::rule_based(co), report);
    co.dilate = true;
    sc.dilated = evaluate_classifier(SkinClassifier::rule_based(co), report);
    if (!gw) res.rule_point = sc.pixels;
    res.scores.push_back(sc);
  }
}

void fill_summary(const Split& split, const Fitted& fitted, const SkinTrainingInput& input,
                  const SkinTrainingOptions& options, size_t skipped, SkinModel& model) {
  SkinTrainingSummary& s = model.training;
  s.created = utc_now();
  s.command = options.command;
  s.photos = static_cast<int>(split.train.size() + (options.refit ? split.validation.size() : 0));
  s.validation_photos = static_cast<int>(split.validation.size());
  s.skipped_photos = static_cast<int>(skipped);
  s.augmentation = describe(options.augmentation);
  s.threshold_rule = to_string(options.threshold_rule);
  if (options.threshold_rule == SkinThresholdRule::kTargetFpr)
    s.threshold_rule += " " + fixed(options.target_fpr, 3);
  s.rects = static_cast<int>(input.rects.size());
  s.pixel_rows = 0;
  for (const SkinPixelTable& t : input.pixel_tables)
    s.pixel_rows += static_cast<int64_t>(t.bgr.size());
  s.skin_pixels = std::accumulate(model.skin_counts.begin(), model.skin_counts.end(), 0.0);
  s.nonskin_pixels = std::accumulate(model.nonskin_counts.begin(), model.nonskin_counts.end(), 0.0);
  if (fitted.has_validation) {
    s.validation_tpr = fitted.validation_point.rates.tpr();
    s.validation_fpr = fitted.validation_point.rates.fpr();
    s.validation_precision = fitted.validation_point.rates.precision();
    s.validation_f1 = fitted.validation_point.rates.f1();
  }
}

}  // namespace

SkinTrainingResult train_skin_model(const SkinTrainingInput& input,
                                    const SkinTrainingOptions& options,
                                    const SkinProgressFn& progress) {
  options.validate();
  const Stopwatch total;
  SkinTrainingResult res;
  Stopwatch watch;
  const std::vector<SkinPhoto> photos = load_photos(input, options, progress, res.skipped);
  const ExtraData extra = load_extra(input, photos.size(), options);
  res.load_ms = watch.elapsed_ms();

  const Split split = split_photos(photos, options);
  for (const SkinPhoto* p : split.train) res.train_photos.push_back(p->name);
  for (const SkinPhoto* p : split.validation) res.validation_photos.push_back(p->name);
  for (const SkinPhoto* p : split.test) res.test_photos.push_back(p->name);
  if (split.train.empty() && extra.rects.empty() && input.pixel_tables.empty())
    throw Error("skin training: no usable training data (" + std::to_string(res.skipped.size()) +
                " bad pairs skipped, no rects, no pixel tables)");

  watch.restart();
  const Fitted fitted = fit(split, extra, options, progress);
  res.model = fitted.final_model;
  res.validation_table = fitted.validation_table;
  fill_summary(split, fitted, input, options, res.skipped.size(), res.model);
  res.model.validate();
  res.count_ms = watch.elapsed_ms();

  watch.restart();
  const bool on_test = !split.test.empty();
  // With a cross-validated threshold the validation photos train the model too: only a separate
  // test split can be reported honestly.
  const bool cv_threshold = options.threshold_folds >= 2 && !photos.empty();
  res.report_split = on_test ? "test" : cv_threshold ? "none" : "validation";
  const std::vector<const SkinPhoto*>& report = on_test ? split.test : split.validation;
  if ((!report.empty() || photos.empty()) && res.report_split != "none")
    report_on(report, split, extra, options, fitted.report_model, res, progress);
  res.evaluate_ms = watch.elapsed_ms();
  res.total_ms = total.elapsed_ms();
  return res;
}

SkinCrossValidation cross_validate_skin_model(const SkinTrainingInput& input,
                                              const SkinTrainingOptions& options, int folds,
                                              const SkinProgressFn& progress) {
  options.validate();
  require_option(folds >= 2 && folds <= 100, "folds", std::to_string(folds), "2..100");
  SkinCrossValidation cv;
  cv.folds = folds;
  std::vector<std::string> skipped;
  const std::vector<SkinPhoto> photos = load_photos(input, options, progress, skipped);
  cv.skipped = skipped;
  int groups = 0;
  for (const SkinPhoto& p : photos) groups = std::max(groups, p.group + 1);
  // fold_of[i]: photos of each folder are shuffled and dealt round-robin to the folds.
  std::vector<int> fold_of(photos.size(), 0);
  std::mt19937_64 rng(options.seed);
  int dealt = 0;
  for (int g = 0; g < groups; ++g) {
    std::vector<size_t> idx;
    for (size_t i = 0; i < photos.size(); ++i)
      if (photos[i].group == g) idx.push_back(i);
    shuffle_indices(idx, rng);
    for (size_t k = 0; k < idx.size(); ++k) fold_of[idx[k]] = (dealt++) % folds;
  }
  SkinTrainingOptions inner = options;
  inner.test_share = 0;
  for (int f = 0; f < folds; ++f) {
    std::vector<SkinPhoto> rest;
    std::vector<const SkinPhoto*> test;
    for (size_t i = 0; i < photos.size(); ++i)
      if (fold_of[i] == f) test.push_back(&photos[i]);
    if (test.empty()) continue;
    // Train/validation split of the other folds (pointers into photos, via a copy of headers).
    for (size_t i = 0; i < photos.size(); ++i)
      if (fold_of[i] != f) rest.push_back(photos[i]);  // cv::Mat copies share pixels
    inner.seed = options.seed + static_cast<uint64_t>(f) + 1;
    Split split = split_photos(rest, inner);
    split.test = test;
    const ExtraData extra = load_extra(input, photos.size(), options);
    const Fitted fitted = fit(split, extra, inner, {});
    const SkinModel& model = inner.refit ? fitted.final_model : fitted.report_model;
    SkinTrainingResult part;
    report_on(test, split, extra, inner, model, part, {});
    if (progress) progress({"folds", f, folds, std::to_string(test.size()) + " test photos"});
    if (cv.scores.empty()) {
      cv.scores = part.scores;
      for (SkinMethodScore& s : cv.scores) s.auc = 0;
    } else {
      for (size_t k = 0; k < cv.scores.size(); ++k) {
        cv.scores[k].pixels += part.scores[k].pixels;
        cv.scores[k].dilated += part.scores[k].dilated;
      }
    }
    for (size_t k = 0; k < cv.scores.size(); ++k)
      if (part.scores[k].auc >= 0)
        cv.scores[k].auc += part.scores[k].auc / folds;
      else
        cv.scores[k].auc = -1;
    cv.fold_f1.push_back(part.scores.front().pixels.f1());
    cv.fold_oracle_f1.push_back(part.roc.empty() ? -1 : best_f1(part.roc).rates.f1());
    cv.fold_thresholds.push_back(model.threshold);
  }
  return cv;
}

}  // namespace headloc
