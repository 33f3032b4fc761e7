// Skin classification across domains and light (issue 11): how much of the true skin a model
// finds, and how many non-skin pixels it takes, on
//   - the rendered workcell scenes of both domains (lib/testing/workcell_scene.h: mesh heads with
//     Monk skin tones, never the training photos), per lighting family and skin tone, as rendered
//     and under three camera changes applied to the rendered 8-bit image (the renderer's colours
//     are linear): dim x0.5, warm white balance (B x0.8, R x1.15), cool (B x1.2, R x0.85);
//   - the held-out photos of data/skin (the trainer's default split: 25 % of each folder, seed 1),
//     as they are and under the same changes in linear light (apply_photometric_change).
//
// Skin truth on the renders: every scene is rendered twice, the second time with each person's
// skin albedo changed in its blue channel; the pixels that differ are skin (the face and ears
// where no hair or hat covers them, the neck, the hands). Non-skin: every other pixel except the
// posters (they show face photos). "head skin share" is what head_eval prints: the share of a
// visible head's pixels (hair and hat included) called skin.
//
//   skin_domain_eval [--scenes N] [--first-seed S] [--model NAME=FILE]... [--train NAME=PRESET]...
//     PRESET: default | rule-gated | seed (training options, trained here on all 60 photos for
//     the renders and on the 75 % split for the photos). Without --model/--train: the shipped
//     models/skin_default.yml and the presets default and rule-gated.
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <iomanip>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "headloc/core/error.h"
#include "headloc/core/format.h"
#include "headloc/skin/skin_model.h"
#include "headloc/skin/skin_training.h"
#include "headloc/testing/synthetic_scene.h"
#include "headloc/testing/workcell_scene.h"

namespace {

using namespace headloc;
namespace fs = std::filesystem;

struct Counts {
  double skin = 0, skin_hit = 0, face = 0, face_hit = 0, non = 0, non_hit = 0;
  double head_px = 0, head_hit = 0;
  void operator+=(const Counts& o) {
    skin += o.skin;
    skin_hit += o.skin_hit;
    face += o.face;
    face_hit += o.face_hit;
    non += o.non;
    non_hit += o.non_hit;
    head_px += o.head_px;
    head_hit += o.head_hit;
  }
};

double ratio(double a, double b) { return b > 0 ? a / b : 0; }

struct Condition {
  std::string name;
  cv::Vec3d gain_bgr;  // applied to the rendered 8-bit values (linear in the renderer)
};
const std::vector<Condition> kConditions = {{"as rendered", {1, 1, 1}},
                                            {"dim x0.5", {0.5, 0.5, 0.5}},
                                            {"warm wb", {0.8, 1, 1.15}},
                                            {"cool wb", {1.2, 1, 0.85}}};

cv::Mat apply_gain(const cv::Mat& bgr, const cv::Vec3d& g) {
  if (g == cv::Vec3d(1, 1, 1)) return bgr;
  cv::Mat out;
  cv::multiply(bgr, cv::Scalar(g[0], g[1], g[2]), out);
  return out;
}

struct RenderedScene {
  cv::Mat left, skin, face, non, heads;  // heads: visible-head pixels (>= 50 % visible)
  std::string lighting;
  std::vector<std::pair<cv::Mat, int>> face_by_tone;
};

RenderedScene render(const WorkcellDomainSpec& spec, int k, std::uint64_t seed,
                     const SyntheticTextures& tex, const HeadLibrary& lib) {
  const WorkcellScene ws = random_workcell_scene(spec, k, seed, tex, lib);
  const SyntheticScene a = render_scene(ws.options, tex);
  SyntheticSceneOptions o2 = ws.options;
  for (SyntheticPerson& p : o2.people)
    p.skin_bgr[0] =
        static_cast<uchar>(p.skin_bgr[0] >= 128 ? p.skin_bgr[0] - 90 : p.skin_bgr[0] + 90);
  const SyntheticScene b = render_scene(o2, tex);
  RenderedScene r;
  r.left = a.left;
  r.lighting = ws.lighting;
  cv::Mat diff;
  cv::absdiff(a.left, b.left, diff);
  std::vector<cv::Mat> ch;
  cv::split(diff, ch);
  cv::Mat changed = (ch[0] > 0) | (ch[1] > 0) | (ch[2] > 0);
  cv::Mat kind(a.labels.size(), CV_8UC1), index(a.labels.size(), CV_8UC1);
  for (int y = 0; y < a.labels.rows; ++y)
    for (int x = 0; x < a.labels.cols; ++x) {
      const std::uint16_t l = a.labels.at<std::uint16_t>(y, x);
      kind.at<uchar>(y, x) = static_cast<uchar>(label_kind(l));
      index.at<uchar>(y, x) = static_cast<uchar>(label_index(l));
    }
  const cv::Mat person_part = (kind == static_cast<int>(SyntheticLabel::kHead)) |
                              (kind == static_cast<int>(SyntheticLabel::kNeck)) |
                              (kind == static_cast<int>(SyntheticLabel::kHand));
  r.skin = changed & person_part;
  const cv::Mat head = kind == static_cast<int>(SyntheticLabel::kHead);
  r.face = r.skin & head;
  r.non = ~r.skin & (kind != static_cast<int>(SyntheticLabel::kPoster));
  r.heads = cv::Mat::zeros(a.labels.size(), CV_8UC1);
  for (size_t i = 0; i < a.heads.size(); ++i) {
    const SyntheticHead& h = a.heads[i];
    const cv::Mat mine = head & (index == static_cast<int>(i));
    if (h.in_image && h.visible_fraction >= 0.5) r.heads |= mine;
    r.face_by_tone.emplace_back(r.face & mine, ws.info[i].skin_tone);
  }
  return r;
}

Counts score(const SkinClassifier& c, const cv::Mat& img, const RenderedScene& s) {
  cv::Mat m;
  c.classify(img, m);
  Counts n;
  n.skin = cv::countNonZero(s.skin);
  n.skin_hit = cv::countNonZero(s.skin & m);
  n.face = cv::countNonZero(s.face);
  n.face_hit = cv::countNonZero(s.face & m);
  n.non = cv::countNonZero(s.non);
  n.non_hit = cv::countNonZero(s.non & m);
  n.head_px = cv::countNonZero(s.heads);
  n.head_hit = cv::countNonZero(s.heads & m);
  return n;
}

void print_row(const std::string& name, const Counts& c) {
  std::cout << "  " << std::left << std::setw(24) << name << std::right << "  face TPR "
            << fixed(ratio(c.face_hit, c.face), 3) << "  all-skin TPR "
            << fixed(ratio(c.skin_hit, c.skin), 3) << "  FPR " << fixed(ratio(c.non_hit, c.non), 3)
            << "  head skin share " << fixed(ratio(c.head_hit, c.head_px), 3) << "\n";
}

SkinTrainingOptions preset(const std::string& name) {
  if (name == "default") return default_skin_training_options();
  if (name == "rule-gated") return rule_gated_skin_training_options();
  if (name == "seed") return seed_skin_training_options();
  // name:option=value,... on top of default
  throw OptionError("unknown preset '" + name + "' (default | rule-gated | seed)");
}

// Extra knobs on a preset: PRESET[,space=S][,bins=AxBxC][,gate=0|1][,aug=0|1][,fpr=F][,rule=R]
SkinTrainingOptions parse_preset(const std::string& text) {
  std::vector<std::string> parts;
  std::string item;
  std::stringstream ss(text);
  while (std::getline(ss, item, ',')) parts.push_back(item);
  SkinTrainingOptions o = preset(parts.at(0));
  for (size_t i = 1; i < parts.size(); ++i) {
    const auto eq = parts[i].find('=');
    const std::string k = parts[i].substr(0, eq), v = parts[i].substr(eq + 1);
    if (k == "space") {
      o.color_space = parse_skin_color_space(v);
    } else if (k == "bins") {
      int a = 0, b = 0, c = 0;
      if (std::sscanf(v.c_str(), "%dx%dx%d", &a, &b, &c) == 3)
        o.bins = {a, b, c};
      else
        o.bins = {std::stoi(v), std::stoi(v), std::stoi(v)};
    } else if (k == "gate") {
      o.rule_gate = v == "1";
    } else if (k == "aug") {
      o.augmentation = v == "1" ? default_skin_augmentation() : SkinAugmentation{};
    } else if (k == "tint") {
      // The default plus green and magenta casts (the other white-balance axis) at every
      // exposure, stride 3.
      SkinAugmentation a = default_skin_augmentation();
      const double gg = std::stod(v);
      for (const double e : {0.1, 0.3, 0.6, 1.0, 1.8})
        for (const double g : {gg, 1 / gg}) {
          SkinPhotometricChange c;
          c.exposure = e;
          c.white_balance_bgr = {1, g, 1};
          a.changes.push_back(c);
        }
      a.stride = 3;
      o.augmentation = a;
    } else if (k == "fpr") {
      o.threshold_rule = SkinThresholdRule::kTargetFpr;
      o.target_fpr = std::stod(v);
    } else if (k == "smooth") {
      o.smoothing_sigma = std::stod(v);
    } else {
      throw OptionError("unknown preset knob '" + k + "'");
    }
  }
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  int scenes = 30;
  std::uint64_t first_seed = 5000;
  std::vector<std::pair<std::string, std::string>> models, trains;
  bool photos_only = false, renders_only = false;
  std::string domain = "both";
  bool chroma = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "skin_domain_eval: " << a << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    const auto named = [&](const std::string& v) {
      const auto eq = v.find('=');
      return eq == std::string::npos ? std::make_pair(v, v)
                                     : std::make_pair(v.substr(0, eq), v.substr(eq + 1));
    };
    if (a == "--scenes")
      scenes = std::stoi(next());
    else if (a == "--first-seed")
      first_seed = std::stoull(next());
    else if (a == "--model")
      models.push_back(named(next()));
    else if (a == "--train")
      trains.push_back(named(next()));
    else if (a == "--photos-only")
      photos_only = true;
    else if (a == "--renders-only")
      renders_only = true;
    else if (a == "--chroma")
      chroma = true;
    else if (a == "--domain")
      domain = next();
    else {
      std::cerr << "skin_domain_eval: unknown option " << a << "\n";
      return 2;
    }
  }
  if (models.empty() && trains.empty()) {
    models.emplace_back("shipped skin_default.yml",
                        std::string(HEADLOC_SOURCE_DIR) + "/models/skin_default.yml");
    trains.emplace_back("default", "default");
    trains.emplace_back("rule-gated", "rule-gated");
  }
  try {
    const fs::path d = fs::path(HEADLOC_SOURCE_DIR) / "data" / "skin";
    SkinTrainingInput in;
    in.pairs = pair_skin_photos({d / "ecu-sample" / "images", d / "pratheepan" / "FacePhoto",
                                 d / "pratheepan" / "FamilyPhoto"},
                                {d / "ecu-sample" / "masks", d / "pratheepan" / "GroundT_FacePhoto",
                                 d / "pratheepan" / "GroundT_FamilyPhoto"})
                   .pairs;
    if (chroma) {
      // Where the training photos' skin lies in chromaticity (r = R/(R+G+B), g = G/(R+G+B)), and
      // how many skin and non-skin photo pixels share each Monk tone's chromaticity (+-0.01).
      std::vector<double> rs, gs;
      std::vector<double> near_skin(11, 0), near_non(11, 0);
      double n_skin = 0, n_non = 0;
      for (const SkinPhotoPair& pr : in.pairs) {
        const SkinPhoto p = load_skin_photo(pr);
        for (int y = 0; y < p.bgr.rows; ++y)
          for (int x = 0; x < p.bgr.cols; ++x) {
            const cv::Vec3b c = p.bgr.at<cv::Vec3b>(y, x);
            const double sum = c[0] + c[1] + c[2] + 1e-9, r = c[2] / sum, g = c[1] / sum;
            const bool sk = p.skin.at<uchar>(y, x) != 0;
            (sk ? n_skin : n_non) += 1;
            if (sk && (x + y) % 7 == 0) {
              rs.push_back(r);
              gs.push_back(g);
            }
            for (int t = 1; t <= 10; ++t) {
              const cv::Vec3b m = monk_skin_tone(t);
              const double ms = m[0] + m[1] + m[2];
              if (std::abs(r - m[2] / ms) < 0.01 && std::abs(g - m[1] / ms) < 0.01)
                (sk ? near_skin : near_non)[static_cast<size_t>(t)] += 1;
            }
          }
      }
      std::sort(rs.begin(), rs.end());
      std::sort(gs.begin(), gs.end());
      const auto q = [](const std::vector<double>& v, double f) {
        return v[static_cast<size_t>(f * static_cast<double>(v.size() - 1))];
      };
      std::cout << "photo skin chromaticity: r p5/p50/p95 " << fixed(q(rs, 0.05), 3) << " "
                << fixed(q(rs, 0.5), 3) << " " << fixed(q(rs, 0.95), 3) << ", g "
                << fixed(q(gs, 0.05), 3) << " " << fixed(q(gs, 0.5), 3) << " "
                << fixed(q(gs, 0.95), 3) << "\n";
      for (int t = 1; t <= 10; ++t) {
        const cv::Vec3b m = monk_skin_tone(t);
        const double ms = m[0] + m[1] + m[2];
        std::cout << "Monk " << t << ": r " << fixed(m[2] / ms, 3) << " g " << fixed(m[1] / ms, 3)
                  << "; photo pixels within 0.01: skin "
                  << fixed(100 * near_skin[static_cast<size_t>(t)] / n_skin, 2) << "%, non-skin "
                  << fixed(100 * near_non[static_cast<size_t>(t)] / n_non, 2) << "%\n";
      }
      return 0;
    }
    std::vector<std::pair<std::string, SkinModel>> all;  // for the renders
    all.reserve(models.size() + trains.size());
    for (const auto& [name, file] : models) all.emplace_back(name, read_skin_model(file));
    std::vector<SkinPhoto> photos;
    photos.reserve(in.pairs.size());
    for (const SkinPhotoPair& p : in.pairs) photos.push_back(load_skin_photo(p));
    const std::vector<SkinPhotometricChange> photo_changes = [] {
      std::vector<SkinPhotometricChange> v(4);
      v[1].exposure = 0.25;
      v[2].white_balance_bgr = {0.8, 1, 1.15};
      v[3].white_balance_bgr = {1.2, 1, 0.85};
      return v;
    }();
    for (const auto& [name, text] : trains) {
      SkinTrainingOptions o = parse_preset(text);
      o.baselines = false;
      if (!renders_only) {
        // Photos: trained on 75 % (the trainer's default split), scored on the other 25 %.
        const SkinTrainingResult r = train_skin_model(in, o);
        std::vector<const SkinPhoto*> test;
        for (const SkinPhoto& p : photos)
          if (std::find(r.test_photos.begin(), r.test_photos.end(), p.name) != r.test_photos.end())
            test.push_back(&p);
        std::cout << "photos held out (" << test.size() << " of " << photos.size() << "), model '"
                  << name << "' trained on the other "
                  << r.train_photos.size() + r.validation_photos.size() << ", threshold "
                  << fixed(r.model.threshold, 3) << ":\n";
        const SkinClassifier c(r.model);
        const char* names[4] = {"as taken", "exposure x0.25", "warm wb", "cool wb"};
        for (size_t k = 0; k < photo_changes.size(); ++k) {
          std::vector<SkinPhoto> changed;
          changed.reserve(test.size());
          for (const SkinPhoto* p : test)
            changed.push_back(
                {p->name, p->group, apply_photometric_change(p->bgr, photo_changes[k]), p->skin});
          std::vector<const SkinPhoto*> ptr;
          ptr.reserve(changed.size());
          for (const SkinPhoto& p : changed) ptr.push_back(&p);
          const SkinRates rt = evaluate_classifier(c, ptr);
          std::cout << "  " << std::left << std::setw(16) << names[k] << std::right << "  TPR "
                    << fixed(rt.tpr(), 3) << "  FPR " << fixed(rt.fpr(), 3) << "  F1 "
                    << fixed(rt.f1(), 3) << "\n";
        }
      }
      if (!photos_only) {
        SkinTrainingOptions full = o;
        full.test_share = 0;
        all.emplace_back(name + " (all 60 photos)", train_skin_model(in, full).model);
      }
    }
    if (photos_only) return 0;
    const SyntheticTextures tex =
        load_workcell_textures(fs::path(HEADLOC_SOURCE_DIR) / "data/faces");
    const HeadLibrary lib = load_head_library(fs::path(HEADLOC_SOURCE_DIR) / "data/heads");
    std::vector<SkinClassifier> classifiers;
    classifiers.reserve(all.size());
    for (const auto& [name, m] : all) classifiers.emplace_back(m);
    for (const WorkcellDomain dom : {WorkcellDomain::kTrain, WorkcellDomain::kTest}) {
      if (domain != "both" && domain != to_string(dom)) continue;
      const WorkcellDomainSpec spec = workcell_domain(dom);
      // [model][condition][lighting], [model][tone]
      std::vector<std::map<std::string, std::map<std::string, Counts>>> by_light(all.size());
      std::vector<std::map<int, std::pair<double, double>>> by_tone(all.size());
      for (int k = 0; k < scenes; ++k) {
        const RenderedScene s =
            render(spec, k, first_seed + static_cast<std::uint64_t>(k), tex, lib);
        for (const Condition& cond : kConditions) {
          const cv::Mat img = apply_gain(s.left, cond.gain_bgr);
          for (size_t m = 0; m < all.size(); ++m) {
            const Counts n = score(classifiers[m], img, s);
            by_light[m][cond.name][s.lighting] += n;
            by_light[m][cond.name]["all"] += n;
            if (cond.gain_bgr == cv::Vec3d(1, 1, 1)) {
              cv::Mat mask;
              classifiers[m].classify(img, mask);
              for (const auto& [face, tone] : s.face_by_tone) {
                by_tone[m][tone].first += cv::countNonZero(face);
                by_tone[m][tone].second += cv::countNonZero(face & mask);
              }
            }
          }
        }
      }
      for (size_t m = 0; m < all.size(); ++m) {
        std::cout << "\n"
                  << to_string(dom) << " domain, " << scenes << " scenes (seeds " << first_seed
                  << "..), model '" << all[m].first << "':\n";
        for (const Condition& cond : kConditions) {
          for (const auto& [light, c] : by_light[m][cond.name])
            print_row(cond.name + ", " + light, c);
        }
        std::cout << "  face TPR by Monk tone (as rendered):";
        for (const auto& [tone, fh] : by_tone[m])
          std::cout << " " << tone << ": " << fixed(ratio(fh.second, fh.first), 2);
        std::cout << "\n";
      }
    }
  } catch (const std::exception& e) {
    std::cerr << "skin_domain_eval: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
