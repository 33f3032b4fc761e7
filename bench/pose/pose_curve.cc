// pose_curve: the pose model's learning curve (issue 13). Two steps, so that the rendering (the
// slow part) is done once:
//   pose_curve --render OUT.yml.gz --identities 0,1,4-25 --people 360 --views 6 [--mirror]
//     renders persons first-person .. first-person + people - 1 (seed as headloc-train-pose),
//     computes every feature set of kSets for each view and writes the samples (one set each);
//   pose_curve --train A.yml.gz[,B.yml.gz] --eval E.yml.gz --people 36,72 --views-per-person 6
//     takes the first P persons of the training files (the last quarter of them calibrates, as
//     headloc-train-pose does) with at most V views each, trains a model on feature set --set
//     and prints one row per P (and per V) of the held-back errors.
//   pose_curve --score-views MODEL --alignment-variants 0,1,2,2a --identities ... --first-person
//     --render-people --render-views: trains nothing; renders the views and scores the run-time
//     estimator with MODEL, one row per alignment variant (docs/pose.md, "Sixth pass").
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <iterator>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/testing/pose_data.h"
#include "headloc/testing/workcell_scene.h"

namespace {

// One line of an experiment's figures: the overall, 1 m, 2 m and |yaw| band rows of
// pose_error_table.
void print_error_line(const char* experiment, const char* name,
                      const std::vector<headloc::PoseErrorRow>& rows) {
  std::printf(
      "%s %-8s yaw %.1f/%.1f pitch %.1f/%.1f roll %.1f  <10 %.0f%%/%.0f%%  1 m %.1f/%.1f"
      "  2 m %.1f/%.1f  |yaw| 0-30 %.1f 30-60 %.1f 60-90 %.1f\n",
      experiment, name, rows[0].mean_abs_deg[0], rows[0].sd_abs_deg[0], rows[0].mean_abs_deg[1],
      rows[0].sd_abs_deg[1], rows[0].mean_abs_deg[2], 100 * rows[0].within_deg[0],
      100 * rows[0].within_deg[1], rows[1].mean_abs_deg[0], rows[1].mean_abs_deg[1],
      rows[2].mean_abs_deg[0], rows[2].mean_abs_deg[1], rows[5].mean_abs_deg[0],
      rows[6].mean_abs_deg[0], rows[7].mean_abs_deg[0]);
}

using namespace headloc;
namespace po = boost::program_options;

constexpr const char* kProgram = "pose_curve";

// The feature sets every render computes (index = --set).
std::vector<PoseFeatureOptions> feature_sets() {
  PoseFeatureOptions shipped;  // the shipped model's: HOG of 32 px, 4 x 4 cells, window 0.26 m
  shipped.intensity = true;
  PoseFeatureOptions blurred = shipped;  // HOG of 16 px (4 px cells): coarser gradients
  blurred.hog_size = 16;
  PoseFeatureOptions wide = shipped;  // window 0.34 m: the whole head's outline and hair
  wide.window_m = 0.34;
  PoseFeatureOptions masked = shipped;  // gradients of the head only (background flat)
  masked.hog_mask = true;
  PoseFeatureOptions coarse = shipped;  // 2 x 2 cells of 16 px: one block, 36 values
  coarse.hog_cells = 2;
  PoseFeatureOptions symmetric = shipped;  // the shipped HOG and the mirror scores
  symmetric.symmetry = true;
  PoseFeatureOptions fine = shipped;  // HOG of 64 px, 8 x 8 cells of 8 px: 1764 values
  fine.hog_size = 64;
  fine.hog_cells = 8;
  PoseFeatureOptions small_cells = shipped;  // HOG of 32 px, 8 x 8 cells of 4 px: 1764 values
  small_cells.hog_cells = 8;
  PoseFeatureOptions pixels = shipped;  // the 32 x 32 grey window itself, standardised
  pixels.pixels = true;
  return {shipped, blurred, wide, masked, coarse, symmetric, fine, small_cells, pixels};
}

std::vector<double> numbers(const std::string& text, const char* option) {
  std::vector<double> v;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    try {
      v.push_back(std::stod(item));
    } catch (const std::exception&) {
      throw OptionError(std::string(option) + " = '" + text + "': expected numbers like 10,100");
    }
  }
  if (v.empty()) throw OptionError(std::string(option) + " = '" + text + "': empty");
  return v;
}

// Persons in order of first appearance, each with its samples grouped by view: a view, its
// mirror (the same pitch, yaw negated) and its jittered copies (make_pose_data's order: given
// centre, mirror, then each copy and its mirror) are one view.
using Person = std::vector<std::vector<PoseSample>>;
std::vector<Person> group_by_person(const std::vector<PoseSample>& samples) {
  std::vector<Person> out;
  std::map<int, size_t> index;
  for (const PoseSample& s : samples) {
    auto [it, fresh] = index.try_emplace(s.identity, out.size());
    if (fresh) out.emplace_back();
    Person& p = out[it->second];
    const bool same_view = !p.empty() && p.back()[0].angles_deg[1] == s.angles_deg[1] &&
                           std::abs(p.back()[0].angles_deg[0]) == std::abs(s.angles_deg[0]);
    if (same_view) {
      p.back().push_back(s);
    } else {
      p.push_back({s});
    }
  }
  return out;
}

// The samples of one view to use: the given centre (and its mirror), then up to `jitter` copies.
// Sample files of version 3 mark the copies (PoseSample::jittered): with jitter 0 only the
// unmarked samples are used, and when the view holds no more copies than asked for, all of them
// (as headloc-train-pose uses them: a view whose given centre or mirror had no features keeps
// its copies, a calibration person none).
size_t view_samples(const std::vector<PoseSample>& view, int jitter) {
  const auto copies = static_cast<size_t>(
      std::count_if(view.begin(), view.end(), [](const PoseSample& s) { return s.jittered; }));
  if (copies > 0 && copies <= 2 * static_cast<size_t>(jitter)) return view.size();
  const bool mirrored = view.size() >= 2 && view[0].angles_deg[0] != 0.0 &&
                        view[1].angles_deg[0] == -view[0].angles_deg[0];
  const size_t per = mirrored ? 2 : 1;
  return std::min(view.size(), per * static_cast<size_t>(1 + jitter));
}

void append(const Person& p, int views, int jitter, std::vector<PoseSample>& to) {
  for (int v = 0; v < std::min<int>(views, static_cast<int>(p.size())); ++v) {
    const std::vector<PoseSample>& view = p[static_cast<size_t>(v)];
    const bool marked =
        std::any_of(view.begin(), view.end(), [](const PoseSample& s) { return s.jittered; });
    if (jitter == 0 && marked) {
      std::copy_if(view.begin(), view.end(), std::back_inserter(to),
                   [](const PoseSample& s) { return !s.jittered; });
      continue;
    }
    to.insert(to.end(), view.begin(),
              view.begin() + static_cast<std::ptrdiff_t>(view_samples(view, jitter)));
  }
}

struct LearnArgs {
  std::vector<std::string> train;
  std::string eval;
  std::vector<double> people, views;
  int set = 0, pca = 64, centres = 1000;
  int jitter = 0;  // jittered copies per view used for the fit persons (calibration: none)
  std::string regressor = "svr", c_grid = "1,3,10", gamma_grid = "1", ridge_grid = "0.01,0.1,1";
  double epsilon = 1.0, depth_weight = 0.0, intensity_weight = 1.0, symmetry_weight = 1.0;
  bool table = false, seen_views = false, yaw_experts = false;
  std::string takeover_grid = "30,40,50", blend_grid = "10";
  // tta: the eval views carry test-time shifts: print each way of combining them.
  bool tta = false, yaw_gate = false, offsets = false, align = false;
  // --score-render: after training, render these views and score the run-time estimator on
  // them with the window alignment off and on (score_pose_views).
  bool score_render = false;
  std::string score_heads, score_ids;
  int score_first = 0, score_people = 0, score_views = 0;
  std::string save;
};

PoseTrainOptions train_options(const LearnArgs& a) {
  PoseTrainOptions o;
  o.features = feature_sets().at(static_cast<size_t>(a.set));
  o.depth_weight = a.depth_weight;
  o.intensity_weight = a.intensity_weight;
  o.symmetry_weight = a.symmetry_weight;
  o.pca_components = a.pca;
  o.c_grid = numbers(a.c_grid, "--c-grid");
  o.gamma_factors = numbers(a.gamma_grid, "--gamma-grid");
  o.ridge_grid = numbers(a.ridge_grid, "--ridge-grid");
  o.epsilon_deg = a.epsilon;
  o.centres = a.centres;
  o.yaw_experts = a.yaw_experts;
  o.yaw_takeover_grid = numbers(a.takeover_grid, "--takeover-grid");
  o.yaw_blend_grid = numbers(a.blend_grid, "--blend-grid");
  o.yaw_gate = a.yaw_gate;
  o.window_alignment = a.align;
  require_option(a.regressor == "svr" || a.regressor == "krr", "--regressor", a.regressor,
                 "svr or krr");
  o.regressor = a.regressor == "svr" ? PoseRegressor::kSvr : PoseRegressor::kKernelRidge;
  return o;
}

std::vector<Person> read_persons(const std::vector<std::string>& files, size_t set) {
  std::vector<Person> out;
  for (const std::string& f : files) {
    const auto sets = read_pose_samples(f);
    if (set >= sets.size()) throw Error(f + ": has no feature set " + std::to_string(set));
    std::vector<Person> p = group_by_person(sets[set]);
    out.insert(out.end(), p.begin(), p.end());
  }
  return out;
}

// Test-time shifts (--tta): the eval file's views hold the given centre and its shifted windows
// (PoseDataOptions::test_shift_m). Prints the table for the given centre alone and for each way
// of combining the view's estimates: the mean of the angles, their median, the estimate of the
// highest min_confidence(), and the mean over the given centre and the two x shifts.
void print_tta(const PoseModel& m, const std::vector<Person>& eval_persons) {
  std::vector<PoseSample> views;
  std::vector<std::vector<PoseEstimate>> est;
  std::vector<PoseEstimate> feature_mean, feature_mean3;  // one prediction of the mean features
  for (const Person& p : eval_persons) {
    for (const std::vector<PoseSample>& v : p) {
      views.push_back(v[0]);
      for (const auto& [n, to] :
           {std::pair<size_t, std::vector<PoseEstimate>*>{v.size(), &feature_mean},
            {std::min<size_t>(3, v.size()), &feature_mean3}}) {
        cv::Mat f = cv::Mat::zeros(v[0].features.size(), CV_32F);
        for (size_t i = 0; i < n; ++i) f += v[i].features / static_cast<double>(n);
        to->push_back(m.predict(f, v[0].depth_m, v[0].measured_share));
      }
      est.emplace_back();
      for (const PoseSample& s : v)
        est.back().push_back(m.predict(s.features, s.depth_m, s.measured_share));
    }
  }
  const auto combine = [&](const char* name, auto&& f) {
    std::vector<PoseEstimate> out;
    out.reserve(est.size());
    for (const auto& e : est) out.push_back(f(e));
    print_error_line("tta", name, pose_error_table(views, out));
  };
  const auto mean_of = [](const std::vector<PoseEstimate>& e, size_t n) {
    PoseEstimate r = e[0];
    n = std::min(n, e.size());
    r.angles_deg = {0, 0, 0};
    for (size_t i = 0; i < n; ++i) r.angles_deg += e[i].angles_deg / static_cast<double>(n);
    return r;
  };
  combine("given", [](const std::vector<PoseEstimate>& e) { return e[0]; });
  combine("mean", [&](const std::vector<PoseEstimate>& e) { return mean_of(e, e.size()); });
  combine("mean3", [&](const std::vector<PoseEstimate>& e) { return mean_of(e, 3); });
  combine("median", [](const std::vector<PoseEstimate>& e) {
    PoseEstimate r = e[0];
    for (int a = 0; a < 3; ++a) {
      std::vector<double> v;
      v.reserve(e.size());
      for (const PoseEstimate& x : e) v.push_back(x.angles_deg[a]);
      std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
      r.angles_deg[a] = v[v.size() / 2];
    }
    return r;
  });
  size_t view = 0;
  combine("fmean", [&](const std::vector<PoseEstimate>&) { return feature_mean[view++]; });
  view = 0;
  combine("fmean3", [&](const std::vector<PoseEstimate>&) { return feature_mean3[view++]; });
  combine("maxconf", [](const std::vector<PoseEstimate>& e) {
    return *std::max_element(e.begin(), e.end(), [](const PoseEstimate& x, const PoseEstimate& y) {
      return x.min_confidence() < y.min_confidence();
    });
  });
  std::fflush(stdout);
}

// Window alignment by a learned offset (--offsets; sample files of version 2, which carry each
// window's offset from the true head centre): a second kernel ridge model on the same features,
// trained on the fit samples (the jittered copies give the offsets their spread) to predict the
// window's offset (x, y, z in mm as its three "angles"). Each eval view's windows (the given
// centre and its test-time shifts) are then ranked by it: the pose of the window with the
// smallest predicted offset, and (a diagnostic, not a method) the window truly nearest the head
// centre.
void print_offsets(const LearnArgs& a, const PoseModel& m, const std::vector<PoseSample>& fit,
                   const std::vector<PoseSample>& cal, const std::vector<Person>& eval_persons) {
  const auto as_offsets = [](std::vector<PoseSample> v) {
    for (PoseSample& s : v) s.angles_deg = s.window_offset_m * 1000.0;
    return v;
  };
  PoseTrainOptions o = train_options(a);
  o.yaw_experts = false;
  PoseTrainReport r;
  const PoseModel off = PoseModel::train(as_offsets(fit), as_offsets(cal), o, &r);
  std::printf("offset model: calibration MAE x %.1f y %.1f z %.1f mm\n", r.calibration_mae_deg[0],
              r.calibration_mae_deg[1], r.calibration_mae_deg[2]);
  std::vector<PoseSample> views;
  std::vector<PoseEstimate> given, oracle, picked, weighted;
  double err_given = 0, err_picked = 0, pred_err = 0;
  int n_pred = 0;
  for (const Person& p : eval_persons) {
    for (const std::vector<PoseSample>& v : p) {
      views.push_back(v[0]);
      std::vector<PoseEstimate> e;
      std::vector<double> truly, predicted;
      for (const PoseSample& s : v) {
        e.push_back(m.predict(s.features, s.depth_m, s.measured_share));
        const cv::Vec3d t = s.window_offset_m * 1000.0;
        const cv::Vec3d q = off.predict(s.features, s.depth_m, s.measured_share).angles_deg;
        truly.push_back(std::hypot(t[0], t[1], t[2] / 2));
        predicted.push_back(std::hypot(q[0], q[1], q[2] / 2));
        pred_err += cv::norm(q - t, cv::NORM_L1) / 3;
        ++n_pred;
      }
      const auto at_min = [](const std::vector<double>& x) {
        return static_cast<size_t>(std::min_element(x.begin(), x.end()) - x.begin());
      };
      given.push_back(e[0]);
      oracle.push_back(e[at_min(truly)]);
      picked.push_back(e[at_min(predicted)]);
      err_given += truly[0];
      err_picked += truly[at_min(predicted)];
      PoseEstimate w = e[0];
      w.angles_deg = {0, 0, 0};
      double sw = 0;
      for (size_t k = 0; k < e.size(); ++k) {
        const double wk = std::exp(-0.5 * std::pow(predicted[k] / 15.0, 2));
        w.angles_deg += wk * e[k].angles_deg;
        sw += wk;
      }
      w.angles_deg /= sw;
      weighted.push_back(w);
    }
  }
  std::printf(
      "offset model on eval windows: MAE %.1f mm per axis; mean |offset| of the window "
      "used: given %.1f mm, picked %.1f mm\n",
      pred_err / std::max(1, n_pred), err_given / static_cast<double>(views.size()),
      err_picked / static_cast<double>(views.size()));
  for (const auto& [name, est] :
       {std::pair<const char*, const std::vector<PoseEstimate>*>{"given", &given},
        {"oracle", &oracle},
        {"picked", &picked},
        {"weighted", &weighted}}) {
    print_error_line("align", name, pose_error_table(views, *est));
  }
  std::fflush(stdout);
}

// One row: P persons x V views; prints calibration choice and the held-back table's rows.
void learn_row(const LearnArgs& a, const std::vector<Person>& persons,
               const std::vector<PoseSample>& eval, const std::vector<Person>& eval_persons,
               int people, int views) {
  if (people > static_cast<int>(persons.size())) {
    std::cout << "skip " << people << " persons: only " << persons.size() << "\n";
    return;
  }
  const int cal_people = std::max(1, people / 4);
  std::vector<PoseSample> fit, cal, seen;
  for (int i = 0; i < people; ++i) {
    const Person& p = persons[static_cast<size_t>(i)];
    if (i < people - cal_people) {
      // --seen-views: the fit persons' views beyond V are scored as "seen persons, new views".
      append(p, views, a.jitter, fit);
      if (a.seen_views) {
        for (size_t v = static_cast<size_t>(views); v < p.size(); ++v) seen.push_back(p[v][0]);
      }
    } else {
      append(p, views, 0, cal);
    }
  }
  const PoseTrainOptions o = train_options(a);
  PoseTrainReport r;
  const auto t0 = std::chrono::steady_clock::now();
  const PoseModel m = PoseModel::train(fit, cal, o, &r);
  const double sec = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const std::vector<PoseErrorRow> rows = pose_error_table(m, eval);
  std::printf(
      "P %4d V %3d J %d  fit %5d cal %5d  cal MAE %.1f/%.1f/%.1f  held-back yaw %.1f/%.1f pitch "
      "%.1f/%.1f roll %.1f  <10 %.0f%%/%.0f%%  1-2 m yaw %.1f %.1f pitch %.1f %.1f  (%s; %d "
      "basis; coarse cal yaw %.1f; %.0f s)\n",
      people, views, a.jitter, r.train_samples, r.calibration_samples, r.calibration_mae_deg[0],
      r.calibration_mae_deg[1], r.calibration_mae_deg[2], rows[0].mean_abs_deg[0],
      rows[0].sd_abs_deg[0], rows[0].mean_abs_deg[1], rows[0].sd_abs_deg[1],
      rows[0].mean_abs_deg[2], 100 * rows[0].within_deg[0], 100 * rows[0].within_deg[1],
      rows[1].mean_abs_deg[0], rows[2].mean_abs_deg[0], rows[1].mean_abs_deg[1],
      rows[2].mean_abs_deg[1], m.regressor_summary().c_str(), m.basis_size(), r.coarse_yaw_mae_deg,
      sec);
  if (a.seen_views && !seen.empty()) {
    const std::vector<PoseErrorRow> s = pose_error_table(m, seen);
    std::printf("  seen persons, new views (%d): yaw %.1f pitch %.1f roll %.1f\n", s[0].n,
                s[0].mean_abs_deg[0], s[0].mean_abs_deg[1], s[0].mean_abs_deg[2]);
  }
  if (a.table) std::cout << format_pose_error_table(rows);
  if (a.tta) print_tta(m, eval_persons);
  if (a.offsets) print_offsets(a, m, fit, cal, eval_persons);
  if (a.align) {
    std::printf("window alignment: calibration |offset| %.1f mm given, %.1f mm aligned%s\n",
                r.offset_given_mm, r.offset_aligned_mm, m.aligns() ? "" : " (not kept)");
  }
  if (a.score_render) {
    const HeadLibrary heads = load_head_library(a.score_heads, kIctHeadVertices);
    SyntheticTextures textures = load_synthetic_textures("data/faces");
    add_procedural_textures(textures);
    PoseDataOptions d;
    d.scene.threads = 2;
    d.scene.identities_per_person = 3;
    d.base_identities = parse_identity_list(a.score_ids, "--identities");
    d.first_person = a.score_first;
    d.people = a.score_people;
    d.views_per_person = a.score_views;
    d.seed = 1;
    const PoseViewScores sc = score_pose_views(m, heads, textures, d);
    for (const auto& [name, est] :
         {std::pair<const char*, const std::vector<PoseEstimate>*>{"first", &sc.first},
          {"aligned", &sc.aligned}}) {
      const std::vector<PoseErrorRow> er = pose_error_table(sc.views, *est);
      std::printf(
          "estimator %-8s n %d yaw %.1f/%.1f pitch %.1f/%.1f roll %.1f  <10 %.0f%%/%.0f%%  "
          "1 m %.1f/%.1f  2 m %.1f/%.1f  |yaw| 0-30 %.1f 30-60 %.1f 60-90 %.1f\n",
          name, er[0].n, er[0].mean_abs_deg[0], er[0].sd_abs_deg[0], er[0].mean_abs_deg[1],
          er[0].sd_abs_deg[1], er[0].mean_abs_deg[2], 100 * er[0].within_deg[0],
          100 * er[0].within_deg[1], er[1].mean_abs_deg[0], er[1].mean_abs_deg[1],
          er[2].mean_abs_deg[0], er[2].mean_abs_deg[1], er[5].mean_abs_deg[0],
          er[6].mean_abs_deg[0], er[7].mean_abs_deg[0]);
      if (a.table) std::cout << format_pose_error_table(er);
    }
  }
  if (!a.save.empty()) m.write(a.save);
  std::fflush(stdout);
}

// The nuisances a render can switch off (diagnostics: what the error comes from).
struct Nuisance {
  double center_error_m = 0.015;
  bool sensor_effects = true;
  int jitter_copies = 0;  // PoseDataOptions::jitter_copies
  double jitter_sd_m = 0.015;
  double test_shift_m = 0.0;  // PoseDataOptions::test_shift_m
};

void render(const std::string& out, const std::string& heads_dir, const std::string& ids, int first,
            int people, int views, bool mirror, std::uint64_t seed, int threads,
            const Nuisance& nuisance, int sets) {
  const HeadLibrary heads = load_head_library(heads_dir, kIctHeadVertices);
  SyntheticTextures textures = load_synthetic_textures("data/faces");
  add_procedural_textures(textures);
  PoseDataOptions d;
  d.scene.threads = threads;
  d.scene.identities_per_person = 3;
  d.scene.center_error_m = nuisance.center_error_m;
  d.scene.sensor_effects = nuisance.sensor_effects;
  d.base_identities = parse_identity_list(ids, "--identities");
  d.first_person = first;
  d.people = people;
  d.views_per_person = views;
  d.mirror = mirror;
  d.jitter_copies = nuisance.jitter_copies;
  d.jitter_sd_m = nuisance.jitter_sd_m;
  d.test_shift_m = nuisance.test_shift_m;
  d.seed = seed;
  std::vector<PoseFeatureOptions> computed = feature_sets();
  if (sets > 0 && sets < static_cast<int>(computed.size()))
    computed.resize(static_cast<size_t>(sets));
  const PoseDataSet s = make_pose_data(heads, textures, d, computed, [](const std::string& l) {
    std::cerr << kProgram << ": " << l << "\n";
  });
  write_pose_samples(out, s.samples);
  std::cout << out << ": " << s.views << " views (" << s.dropped << " without features), "
            << s.samples[0].size() << " samples, " << static_cast<int>(s.seconds) << " s\n";
}

// --score-views M --alignment-variants 1,2,3,2a,3s2: the run-time estimator with model M (no
// training) on rendered views, one row per estimator variant: N alignment steps
// (PoseEstimatorOptions::alignment_steps), "a" the mean of the moved windows' angles
// (average_aligned), "sX" no further step once the predicted offset is under X mm
// (alignment_stop_m), "m" each look's angles the mean of the window's and its mirror's (network
// models: mirror_average); "0" the first window alone (align off).
std::vector<std::pair<std::string, PoseEstimatorOptions>> alignment_variants(
    const std::string& text) {
  std::vector<std::pair<std::string, PoseEstimatorOptions>> out;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    PoseEstimatorOptions o;
    o.mirror_average = false;  // only with "m" (the estimator's default has it on)
    size_t at = 0;
    try {
      o.alignment_steps = std::stoi(item, &at);
    } catch (const std::exception&) {
      at = 0;
    }
    if (at == 0) {
      throw OptionError("--alignment-variants '" + item + "': expected e.g. 1, 2, 3a, 3s2");
    }
    if (o.alignment_steps == 0) {
      o.align = false;
      o.alignment_steps = 1;
    }
    while (at < item.size()) {
      if (item[at] == 'a') {
        o.average_aligned = true;
        ++at;
      } else if (item[at] == 'm') {
        o.mirror_average = true;
        ++at;
      } else if (item[at] == 's' && at + 1 < item.size()) {
        size_t used = 0;
        o.alignment_stop_m = std::stod(item.substr(at + 1), &used) / 1000.0;
        at += 1 + used;
      } else {
        throw OptionError("--alignment-variants '" + item + "': expected e.g. 1, 2, 3a, 3s2");
      }
    }
    o.validate();
    out.emplace_back(item, o);
  }
  if (out.empty()) throw OptionError("--alignment-variants: empty");
  return out;
}

// --views-csv: one row per view and variant, the truth beside the estimate (for a look at the
// views that fail).
void write_views_csv(const std::string& path,
                     const std::vector<std::pair<std::string, PoseEstimatorOptions>>& variants,
                     const PoseViewScores& sc) {
  std::ofstream out(path);
  if (!out) throw FileError(path, "cannot be opened for writing");
  out << "variant,view,person,depth_m,yaw,pitch,roll,yaw_est,pitch_est,roll_est,"
         "confidence_yaw,confidence_pitch\n";
  for (size_t i = 0; i < variants.size(); ++i) {
    const std::vector<PoseEstimate>& est = sc.variant_estimates[i];
    for (size_t j = 0; j < est.size(); ++j) {
      const PoseSample& v = sc.views[j];
      out << variants[i].first << ',' << j << ',' << v.identity << ',' << v.depth_m;
      for (int a = 0; a < 3; ++a) out << ',' << v.angles_deg[a];
      for (int a = 0; a < 3; ++a) out << ',' << est[j].angles_deg[a];
      out << ',' << est[j].confidence[0] << ',' << est[j].confidence[1] << '\n';
    }
  }
  if (!out) throw FileError(path, "could not be written");
}

void score_views(const std::string& model_path, const std::string& variants_text,
                 const std::string& heads_dir, const std::string& ids, int first, int people,
                 int views, std::uint64_t seed, int threads, bool table,
                 const std::string& views_csv) {
  const PoseModel m = PoseModel::read(model_path);
  const auto variants = alignment_variants(variants_text);
  const HeadLibrary heads = load_head_library(heads_dir, kIctHeadVertices);
  const SyntheticTextures textures = load_workcell_textures("data/faces");
  PoseDataOptions d;
  d.scene.threads = threads;
  d.scene.identities_per_person = 3;
  d.base_identities = parse_identity_list(ids, "--identities");
  d.first_person = first;
  d.people = people;
  d.views_per_person = views;
  d.seed = seed;
  std::vector<PoseEstimatorOptions> options;
  options.reserve(variants.size());
  for (const auto& v : variants) options.push_back(v.second);
  const auto t0 = std::chrono::steady_clock::now();
  const PoseViewScores sc = score_pose_views(
      m, heads, textures, d,
      [](const std::string& l) { std::cerr << kProgram << ": " << l << "\n"; }, options);
  std::printf(
      "%s on identities %s, persons %d..%d x %d views, seed %llu: %zu views with "
      "features of %d, %.0f s\n",
      model_path.c_str(), ids.c_str(), first, first + people - 1, views,
      static_cast<unsigned long long>(seed), sc.views.size(), sc.rendered,
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  for (size_t i = 0; i < variants.size(); ++i) {
    const std::vector<PoseEstimate>& est = sc.variant_estimates[i];
    double looks = 0.0, left_mm = 0.0, given_mm = 0.0;
    for (size_t j = 0; j < est.size(); ++j) {
      looks += est[j].alignment_looks;
      const cv::Vec3d& o = sc.views[j].window_offset_m;
      // The window the angles came from: moved by the estimate's offset (clamped as the
      // estimator does) when it looked at a moved window.
      const double lim = options[i].max_alignment_m;
      const cv::Vec2d mv = est[j].aligned
                               ? cv::Vec2d(std::clamp(est[j].window_offset_m[0], -lim, lim),
                                           std::clamp(est[j].window_offset_m[1], -lim, lim))
                               : cv::Vec2d(0, 0);
      given_mm += 1000.0 * std::hypot(o[0], o[1]);
      left_mm += 1000.0 * std::hypot(o[0] - mv[0], o[1] - mv[1]);
    }
    const double count = est.empty() ? 1.0 : static_cast<double>(est.size());
    const std::vector<PoseErrorRow> er = pose_error_table(sc.views, est);
    std::printf("steps %-6s looks %.2f |x,y offset| %.1f -> %.1f mm ", variants[i].first.c_str(),
                1.0 + looks / count, given_mm / count, left_mm / count);
    print_error_line("", "", er);
    if (table) {
      std::cout << format_pose_error_table(er);
    }
  }
  std::fflush(stdout);
  if (!views_csv.empty()) write_views_csv(views_csv, variants, sc);
}

int run(int argc, char** argv) {
  LearnArgs a;
  std::string render_out, heads = "../shared/data/ict-facekit/FaceXModel", ids = "0,1,4-25";
  std::string train, people = "36", views = "1000", views_csv;
  int first = 0, render_people = 36, render_views = 6, threads = 2, render_sets = 0;
  std::uint64_t seed = 1;
  bool mirror = false;
  std::string score, score_model, variants = "0,1,2,3";
  Nuisance nuisance;
  bool no_sensor_effects = false;
  po::options_description desc("Options");
  desc.add_options()("render", po::value(&render_out), "render samples into this file")(
      "heads", po::value(&heads)->default_value(heads), "head meshes")(
      "identities", po::value(&ids)->default_value(ids), "identities the persons mix")(
      "first-person", po::value(&first)->default_value(first), "first person index")(
      "render-people", po::value(&render_people)->default_value(render_people), "persons")(
      "render-views", po::value(&render_views)->default_value(render_views), "views each")(
      "mirror", po::bool_switch(&mirror), "add mirror images")(
      "sets", po::value(&render_sets)->default_value(0),
      "render: compute only the first N feature sets (1: the shipped features; 0: all)")(
      "center-error", po::value(&nuisance.center_error_m)->default_value(nuisance.center_error_m),
      "sd of the head centre given to the features, m")(
      "no-sensor-effects", po::bool_switch(&no_sensor_effects), "no lens, Bayer, JPEG, noise")(
      "jitter", po::value(&nuisance.jitter_copies)->default_value(0),
      "render: jittered copies per view (features at other head centres)")(
      "jitter-sd", po::value(&nuisance.jitter_sd_m)->default_value(nuisance.jitter_sd_m),
      "render: sd of the jittered centres, m (depth twice this)")(
      "test-shift", po::value(&nuisance.test_shift_m)->default_value(0.0),
      "render: also the features at the given centre +- this (x, y; depth twice), m")(
      "tta", po::bool_switch(&a.tta),
      "train: the eval views carry test-time shifts; print each way of combining them")(
      "align", po::bool_switch(&a.align), "krr: window alignment (predicted window offset)")(
      "score-render", po::bool_switch(&a.score_render),
      "train: then render --identities, --first-person, --render-people x --render-views and "
      "score the run-time estimator, alignment off and on")(
      "offsets", po::bool_switch(&a.offsets),
      "train: also a window-offset model; rank the eval views' shifted windows by it")(
      "yaw-gate", po::bool_switch(&a.yaw_gate), "krr yaw experts: the gated soft blend")(
      "blend-grid", po::value(&a.blend_grid)->default_value(a.blend_grid),
      "krr yaw experts: blend widths searched, deg")(
      "jitter-use", po::value(&a.jitter)->default_value(0),
      "train: jittered copies per view of the fit persons to use (calibration: none)")(
      "seed", po::value(&seed)->default_value(seed), "seed")(
      "threads", po::value(&threads)->default_value(threads), "threads")(
      "train", po::value(&train), "training sample files, comma-separated")(
      "eval", po::value(&a.eval), "held-back sample file")(
      "people", po::value(&people)->default_value(people), "person counts, comma-separated")(
      "views-per-person", po::value(&views)->default_value(views), "views per person counts")(
      "set", po::value(&a.set)->default_value(a.set), "feature set (see feature_sets())")(
      "pca", po::value(&a.pca)->default_value(a.pca), "PCA components")(
      "regressor", po::value(&a.regressor)->default_value(a.regressor), "svr or krr")(
      "c-grid", po::value(&a.c_grid)->default_value(a.c_grid), "SVR C values")(
      "gamma-grid", po::value(&a.gamma_grid)->default_value(a.gamma_grid), "gamma factors")(
      "ridge-grid", po::value(&a.ridge_grid)->default_value(a.ridge_grid), "KRR ridge values")(
      "centres", po::value(&a.centres)->default_value(a.centres), "KRR basis size")(
      "epsilon", po::value(&a.epsilon)->default_value(a.epsilon), "SVR epsilon, deg")(
      "depth-weight", po::value(&a.depth_weight)->default_value(a.depth_weight),
      "weight of the depth cells (0: intensity only)")(
      "intensity-weight", po::value(&a.intensity_weight)->default_value(a.intensity_weight),
      "weight of the HOG (0 with depth weight 1: the seed's depth only)")(
      "symmetry-weight", po::value(&a.symmetry_weight)->default_value(a.symmetry_weight),
      "weight of the mirror scores (set 5)")("table", po::bool_switch(&a.table),
                                             "print the full held-back table per row")(
      "yaw-experts", po::bool_switch(&a.yaw_experts), "krr: coarse-to-fine yaw (side experts)")(
      "takeover-grid", po::value(&a.takeover_grid)->default_value(a.takeover_grid),
      "krr yaw experts: takeover |yaw| values searched, deg")(
      "seen-views", po::bool_switch(&a.seen_views),
      "score the fit persons' views beyond --views-per-person")(
      "save", po::value(&a.save), "write the (last) model to this file")(
      "score", po::value(&score), "only score this model file on --eval (its feature set)")(
      "views-csv", po::value(&views_csv),
      "with --score-views: write each view's truth and estimate per variant to this CSV file")(
      "score-views", po::value(&score_model),
      "only score this model file with the run-time estimator on rendered views (--heads, "
      "--identities, --first-person, --render-people x --render-views, --seed), one row per "
      "--alignment-variants")("alignment-variants", po::value(&variants)->default_value(variants),
                              "with --score-views: estimator variants, e.g. 0,1,2,3,2a,3s2,1m (0: "
                              "no alignment; N steps; m: "
                              "the mean with the mirrored window (network models); "
                              "a: mean of the moved windows' angles; sX: stop under X mm)");
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm, std::string(kProgram) + " [options]")) {
    return app::kExitSuccess;
  }
  if (!render_out.empty()) {
    nuisance.sensor_effects = !no_sensor_effects;
    render(render_out, heads, ids, first, render_people, render_views, mirror, seed, threads,
           nuisance, render_sets);
    return app::kExitSuccess;
  }
  if (!score_model.empty()) {
    score_views(score_model, variants, heads, ids, first, render_people, render_views, seed,
                threads, a.table, views_csv);
    return app::kExitSuccess;
  }
  if (!score.empty()) {
    const PoseModel m = PoseModel::read(score);
    const std::vector<PoseFeatureOptions> sets = feature_sets();
    const auto it = std::find(sets.begin(), sets.end(), m.feature_options());
    if (it == sets.end()) throw Error(score + ": its feature options are not among the sets");
    const auto eval_sets = read_pose_samples(a.eval);
    const std::vector<PoseSample>& eval = eval_sets.at(static_cast<size_t>(it - sets.begin()));
    std::cout << score << " (" << m.regressor_summary() << "; " << m.description << ")\n"
              << format_pose_error_table(pose_error_table(m, eval));
    return app::kExitSuccess;
  }
  a.score_heads = heads;
  a.score_ids = ids;
  a.score_first = first;
  a.score_people = render_people;
  a.score_views = render_views;
  std::stringstream ss(train);
  for (std::string f; std::getline(ss, f, ',');) a.train.push_back(f);
  require_option(!a.train.empty() && !a.eval.empty(), "--train, --eval", train + ", " + a.eval,
                 "both given");
  const std::vector<Person> persons = read_persons(a.train, static_cast<size_t>(a.set));
  const auto eval_sets = read_pose_samples(a.eval);
  const std::vector<PoseSample>& all_eval = eval_sets.at(static_cast<size_t>(a.set));
  // With --tta the table rows score the given centres only (each view's first sample).
  const std::vector<Person> eval_persons = group_by_person(all_eval);
  std::vector<PoseSample> eval;
  if (a.tta) {
    for (const Person& p : eval_persons) {
      for (const auto& v : p) eval.push_back(v[0]);
    }
  } else {
    eval = all_eval;
  }
  std::cout << persons.size() << " training persons, " << eval.size() << " held-back views; set "
            << a.set << ", " << a.regressor << "\n";
  for (double p : numbers(people, "--people")) {
    for (double v : numbers(views, "--views-per-person")) {
      learn_row(a, persons, eval, eval_persons, static_cast<int>(p), static_cast<int>(v));
    }
  }
  return app::kExitSuccess;
}

}  // namespace

int main(int argc, char** argv) {
  return headloc::app::run_main(kProgram, [&] { return run(argc, argv); });
}
