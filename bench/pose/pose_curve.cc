// pose_curve: the pose model's learning curve (issue 13). Two steps, so that the rendering (the
// slow part) is done once:
//   pose_curve --render OUT.yml.gz --identities 0,1,4-25 --people 360 --views 6 [--mirror]
//     renders persons first-person .. first-person + people - 1 (seed as headloc-train-pose),
//     computes every feature set of kSets for each view and writes the samples (one set each);
//   pose_curve --train A.yml.gz[,B.yml.gz] --eval E.yml.gz --people 36,72 --views-per-person 6
//     takes the first P persons of the training files (the last quarter of them calibrates, as
//     headloc-train-pose does) with at most V views each, trains a model on feature set --set
//     and prints one row per P (and per V) of the held-back errors.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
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
  return {shipped, blurred, wide, masked, coarse};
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
size_t view_samples(const std::vector<PoseSample>& view, int jitter) {
  const bool mirrored = view.size() >= 2 && view[0].angles_deg[0] != 0.0 &&
                        view[1].angles_deg[0] == -view[0].angles_deg[0];
  const size_t per = mirrored ? 2 : 1;
  return std::min(view.size(), per * static_cast<size_t>(1 + jitter));
}

void append(const Person& p, int views, int jitter, std::vector<PoseSample>& to) {
  for (int v = 0; v < std::min<int>(views, static_cast<int>(p.size())); ++v) {
    const std::vector<PoseSample>& view = p[static_cast<size_t>(v)];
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
  double epsilon = 1.0, depth_weight = 0.0, intensity_weight = 1.0;
  bool table = false, seen_views = false, yaw_experts = false;
  std::string takeover_grid = "30,40,50";
  std::string save;
};

PoseTrainOptions train_options(const LearnArgs& a) {
  PoseTrainOptions o;
  o.features = feature_sets().at(static_cast<size_t>(a.set));
  o.depth_weight = a.depth_weight;
  o.intensity_weight = a.intensity_weight;
  o.pca_components = a.pca;
  o.c_grid = numbers(a.c_grid, "--c-grid");
  o.gamma_factors = numbers(a.gamma_grid, "--gamma-grid");
  o.ridge_grid = numbers(a.ridge_grid, "--ridge-grid");
  o.epsilon_deg = a.epsilon;
  o.centres = a.centres;
  o.yaw_experts = a.yaw_experts;
  o.yaw_takeover_grid = numbers(a.takeover_grid, "--takeover-grid");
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

// One row: P persons x V views; prints calibration choice and the held-back table's rows.
void learn_row(const LearnArgs& a, const std::vector<Person>& persons,
               const std::vector<PoseSample>& eval, int people, int views) {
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
  if (!a.save.empty()) m.write(a.save);
  std::fflush(stdout);
}

// The nuisances a render can switch off (diagnostics: what the error comes from).
struct Nuisance {
  double center_error_m = 0.015;
  bool sensor_effects = true;
  int jitter_copies = 0;  // PoseDataOptions::jitter_copies
  double jitter_sd_m = 0.015;
};

void render(const std::string& out, const std::string& heads_dir, const std::string& ids, int first,
            int people, int views, bool mirror, std::uint64_t seed, int threads,
            const Nuisance& nuisance) {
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
  d.seed = seed;
  const PoseDataSet s =
      make_pose_data(heads, textures, d, feature_sets(),
                     [](const std::string& l) { std::cerr << kProgram << ": " << l << "\n"; });
  write_pose_samples(out, s.samples);
  std::cout << out << ": " << s.views << " views (" << s.dropped << " without features), "
            << s.samples[0].size() << " samples, " << static_cast<int>(s.seconds) << " s\n";
}

int run(int argc, char** argv) {
  LearnArgs a;
  std::string render_out, heads = "../shared/data/ict-facekit/FaceXModel", ids = "0,1,4-25";
  std::string train, people = "36", views = "1000";
  int first = 0, render_people = 36, render_views = 6, threads = 2;
  std::uint64_t seed = 1;
  bool mirror = false;
  std::string score;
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
      "center-error", po::value(&nuisance.center_error_m)->default_value(nuisance.center_error_m),
      "sd of the head centre given to the features, m")(
      "no-sensor-effects", po::bool_switch(&no_sensor_effects), "no lens, Bayer, JPEG, noise")(
      "jitter", po::value(&nuisance.jitter_copies)->default_value(0),
      "render: jittered copies per view (features at other head centres)")(
      "jitter-sd", po::value(&nuisance.jitter_sd_m)->default_value(nuisance.jitter_sd_m),
      "render: sd of the jittered centres, m (depth twice this)")(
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
      "table", po::bool_switch(&a.table), "print the full held-back table per row")(
      "yaw-experts", po::bool_switch(&a.yaw_experts), "krr: coarse-to-fine yaw (side experts)")(
      "takeover-grid", po::value(&a.takeover_grid)->default_value(a.takeover_grid),
      "krr yaw experts: takeover |yaw| values searched, deg")(
      "seen-views", po::bool_switch(&a.seen_views),
      "score the fit persons' views beyond --views-per-person")(
      "save", po::value(&a.save), "write the (last) model to this file")(
      "score", po::value(&score), "only score this model file on --eval (its feature set)");
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm, std::string(kProgram) + " [options]")) {
    return app::kExitSuccess;
  }
  if (!render_out.empty()) {
    nuisance.sensor_effects = !no_sensor_effects;
    render(render_out, heads, ids, first, render_people, render_views, mirror, seed, threads,
           nuisance);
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
  std::stringstream ss(train);
  for (std::string f; std::getline(ss, f, ',');) a.train.push_back(f);
  require_option(!a.train.empty() && !a.eval.empty(), "--train, --eval", train + ", " + a.eval,
                 "both given");
  const std::vector<Person> persons = read_persons(a.train, static_cast<size_t>(a.set));
  const auto eval_sets = read_pose_samples(a.eval);
  const std::vector<PoseSample>& eval = eval_sets.at(static_cast<size_t>(a.set));
  std::cout << persons.size() << " training persons, " << eval.size() << " held-back views; set "
            << a.set << ", " << a.regressor << "\n";
  for (double p : numbers(people, "--people")) {
    for (double v : numbers(views, "--views-per-person")) {
      learn_row(a, persons, eval, static_cast<int>(p), static_cast<int>(v));
    }
  }
  return app::kExitSuccess;
}

}  // namespace

int main(int argc, char** argv) {
  return headloc::app::run_main(kProgram, [&] { return run(argc, argv); });
}
