// pose_eval: head pose on held-back identities (issue 13). Renders TRAIN-identity persons
// (identity000, identity001 mixed) and held-back persons (identity002, identity003), computes
// depth-only and depth+intensity features of the same views, trains one model on each, and
// prints the error tables (mean and sd of |error|, share within 10 deg, by distance and yaw
// band) of both, of the shipped model (--model) when given, and the time per head.
// --head-mesh FILE.obj[.gz] [--head-texture IMG]: trains nothing; scores --model (default
// models/pose_default.yml.gz) on views of that one mesh (any scanned head): the held-back
// persons' views (--eval-people x --views, the same yaw, pitch, roll, distance and camera
// draws), every person wearing the mesh.
#include <algorithm>
#include <chrono>
#include <filesystem>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "common/cli.h"
#include "common/head_mesh_args.h"
#include "headloc/core/error.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/testing/pose_data.h"
#include "headloc/testing/scene_folder.h"
#include "headloc/testing/workcell_scene.h"

namespace {

using namespace headloc;
namespace po = boost::program_options;

constexpr const char* kProgram = "pose_eval";

double median(std::vector<double> v) {
  if (v.empty()) return 0.0;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

// Time per head of PoseModel::predict on the samples' features (features extraction is timed
// by pose_bench on whole frames).
double predict_ms(const PoseModel& m, const std::vector<PoseSample>& samples) {
  std::vector<double> t;
  for (const PoseSample& s : samples) {
    const auto t0 = std::chrono::steady_clock::now();
    (void)m.predict(s.features, s.depth_m, s.measured_share);
    t.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  return median(t);
}

struct EvalModel {
  const char* key;  // --only
  const char* name;
  size_t set;  // feature set index
  double depth_weight, intensity_weight;
};

// --head-mesh: the model on eval_people x views views of the one mesh (persons 100000.., as the
// held-back persons of the main evaluation, so the views' angles, distances and cameras match).
int run_head_mesh(const app::HeadMeshArgs& mesh_args, const po::variables_map& vm) {
  for (const char* o : {"cache", "train-identities", "eval-identities", "only", "mirror"}) {
    if (vm.count(o) && !vm[o].defaulted()) {
      throw OptionError(std::string("--") + o + " does not apply with --head-mesh");
    }
  }
  const std::shared_ptr<const HeadMesh> mesh = app::load_head_mesh_arg(mesh_args, vm);
  const std::string model_path =
      vm.count("model") ? vm["model"].as<std::string>() : "models/pose_default.yml.gz";
  const PoseModel m = PoseModel::read(model_path);
  const SyntheticTextures textures = load_workcell_textures(vm["textures"].as<std::string>());
  PoseDataOptions d;
  d.scene.threads = vm["threads"].as<int>();
  d.people = vm["eval-people"].as<int>();
  d.views_per_person = vm["views"].as<int>();
  d.seed = vm["eval-seed"].as<std::uint64_t>();
  d.ideal_depth = vm["ideal-depth"].as<bool>();
  d.base_identities = {0};
  d.scene.identities_per_person = 0;
  d.first_person = 100000;
  d.mirror = false;
  const auto say = [](const std::string& s) { std::cerr << kProgram << ": " << s << "\n"; };
  const PoseDataSet ev =
      make_pose_data(single_head_library(mesh), textures, d, {m.feature_options()}, say);
  std::cout << "pose_eval --head-mesh " << mesh_args.mesh
            << (mesh_args.texture.empty() ? "" : " (texture " + mesh_args.texture + ")") << ": "
            << ev.views << " views of " << d.people << " persons (" << ev.dropped
            << " without features), " << (d.ideal_depth ? "ideal depth" : "SAD stereo disparity")
            << ", rendered in " << static_cast<int>(ev.seconds) << " s\n"
            << model_path << " (" << m.description << "):\n"
            << format_pose_error_table(pose_error_table(m, ev.samples.at(0)));
  return app::kExitSuccess;
}

int run(int argc, char** argv) {
  int train_people = 24, views = 40, eval_people = 12, pca = 24, threads = 2, per_person = 0;
  int hog_size = 32;
  std::uint64_t seed = 1;
  bool ideal_depth = false, hog_mask = false, mirror = false, yaw_experts = false;
  std::string model_path, heads_dir = "data/heads", textures_dir = "data/faces", cache;
  std::string train_ids = "0,1", eval_ids = "2,3", c_grid = "10,100,1000", gamma_grid = "0.25,1";
  std::string only;
  app::HeadMeshArgs mesh_args;
  po::options_description desc("Options");
  desc.add_options()("train-people", po::value(&train_people)->default_value(train_people),
                     "training persons (the last quarter calibrates)")(
      "views", po::value(&views)->default_value(views), "views per person")(
      "eval-people", po::value(&eval_people)->default_value(eval_people), "held-back persons")(
      "eval-seed", po::value(&seed)->default_value(seed),
      "seed of the training views (as "
      "headloc-train-pose --seed)")("pca", po::value(&pca)->default_value(pca), "PCA components")(
      "ideal-depth", po::bool_switch(&ideal_depth),
      "features from the renderer's exact disparity (an ideal depth camera)")(
      "model", po::value(&model_path),
      "also score this model (e.g. models/pose_default.yml.gz); with --head-mesh the model "
      "scored (default models/pose_default.yml.gz)")(
      "heads", po::value(&heads_dir)->default_value(heads_dir),
      "head meshes (data/heads, or ../shared/data/ict-facekit/FaceXModel for all 30)")(
      "train-identities", po::value(&train_ids)->default_value(train_ids),
      "identities the training persons mix, e.g. 0,1,4-25")(
      "eval-identities", po::value(&eval_ids)->default_value(eval_ids),
      "identities the held-back persons mix (none of the training ones)")(
      "identities-per-person", po::value(&per_person)->default_value(per_person),
      "each person mixes this many of its identities (0: all)")(
      "hog-size", po::value(&hog_size)->default_value(hog_size),
      "side of the resampled grey window for the HOG (16, 32, 64)")(
      "c-grid", po::value(&c_grid)->default_value(c_grid), "SVR C values searched")(
      "gamma-grid", po::value(&gamma_grid)->default_value(gamma_grid),
      "SVR gamma factors searched (gamma = factor / components)")(
      "only", po::value(&only),
      "train only these models (comma-separated): depth, both, intensity, both-fine, "
      "intensity-fine (default: all)")(
      "hog-mask", po::bool_switch(&hog_mask),
      "paint the background flat before the HOG (PoseFeatureOptions::hog_mask)")(
      "yaw-experts", po::bool_switch(&yaw_experts),
      "also try a coarse-to-fine yaw (intensity only): one model per side beyond 30 deg")(
      "mirror", po::bool_switch(&mirror),
      "training and calibration views also give their mirror images (yaw, roll negated)")(
      "cache", po::value(&cache),
      "sample file (.yml.gz): read when it exists (no rendering), else written after rendering")(
      "textures", po::value(&textures_dir)->default_value(textures_dir), "scene photos")(
      "threads", po::value(&threads)->default_value(threads), "render and disparity threads");
  app::add_head_mesh_options(desc, mesh_args);
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm, std::string(kProgram) + " [options]")) {
    return app::kExitSuccess;
  }
  if (!mesh_args.mesh.empty()) return run_head_mesh(mesh_args, vm);
  const std::vector<int> tids = parse_identity_list(train_ids, "--train-identities");
  const std::vector<int> eids = parse_identity_list(eval_ids, "--eval-identities");
  for (int t : tids) {
    for (int e : eids) require_option(t != e, "--eval-identities", eval_ids, "not in training");
  }
  const auto say = [](const std::string& s) { std::cerr << kProgram << ": " << s << "\n"; };
  PoseFeatureOptions depth_only, with_intensity, fine;
  with_intensity.intensity = true;
  with_intensity.hog_size = hog_size;
  fine = with_intensity;
  fine.hog_size = 64;
  fine.hog_cells = 8;
  fine.hog_mask = hog_mask;
  with_intensity.hog_mask = hog_mask;
  const std::vector<PoseFeatureOptions> sets{depth_only, with_intensity, fine};
  const size_t parts = 3 * sets.size();

  // sets x {fit, calibration, evaluation}: index 3 * set + part.
  std::vector<std::vector<PoseSample>> data;
  if (!cache.empty() && std::filesystem::exists(cache)) {
    data = read_pose_samples(cache);
    if (data.size() != parts) throw Error(cache + ": expected " + std::to_string(parts) + " sets");
    say("read " + cache + " (no rendering; its options are those it was written with)");
  } else {
    const HeadLibrary heads = load_head_library(heads_dir, kIctHeadVertices);
    const SyntheticTextures textures = load_workcell_textures(textures_dir);
    PoseDataOptions d;
    d.scene.threads = threads;
    d.scene.identities_per_person = per_person;
    d.base_identities = tids;
    d.views_per_person = views;
    d.seed = seed;
    d.ideal_depth = ideal_depth;
    d.mirror = mirror;
    const int cal_people = std::max(1, train_people / 4);
    d.people = train_people - cal_people;
    const PoseDataSet fit = make_pose_data(heads, textures, d, sets, say);
    d.first_person = d.people;
    d.people = cal_people;
    const PoseDataSet cal = make_pose_data(heads, textures, d, sets, say);
    d.base_identities = eids;
    d.mirror = false;
    d.first_person = 100000;
    d.people = eval_people;
    const PoseDataSet ev = make_pose_data(heads, textures, d, sets, say);
    data.resize(parts);
    for (size_t s = 0; s < sets.size(); ++s) {
      data[3 * s] = fit.samples[s];
      data[3 * s + 1] = cal.samples[s];
      data[3 * s + 2] = ev.samples[s];
    }
    say("rendered " + std::to_string(fit.views + cal.views + ev.views) + " views in " +
        std::to_string(static_cast<int>(fit.seconds + cal.seconds + ev.seconds)) + " s");
    if (!cache.empty()) write_pose_samples(cache, data);
  }
  std::cout << "pose_eval (" << (ideal_depth ? "ideal depth" : "SAD stereo disparity")
            << "): " << data[0].size() << " training + " << data[1].size()
            << " calibration samples, " << data[2].size() << " held-back ("
            << (cache.empty() ? "" : cache + "; ") << "identities " << train_ids << " / "
            << eval_ids << " if rendered now)\n";
  const auto grid = [](const std::string& text, const char* option) {
    std::vector<double> v;
    std::stringstream ss(text);
    for (std::string item; std::getline(ss, item, ',');) {
      try {
        v.push_back(std::stod(item));
      } catch (const std::exception&) {
        throw OptionError(std::string(option) + " = '" + text + "': expected numbers like 10,100");
      }
    }
    return v;
  };
  const std::vector<EvalModel> models = {
      {"depth", "depth only", 0, 1.0, 1.0},
      {"both", "depth + intensity (HOG)", 1, 1.0, 1.0},
      {"intensity", "intensity only (HOG)", 1, 0.0, 1.0},
      {"both-fine", "depth + intensity (HOG of 64 px, 8 x 8 cells)", 2, 1.0, 1.0},
      {"intensity-fine", "intensity only (HOG of 64 px, 8 x 8 cells)", 2, 0.0, 1.0}};
  for (const EvalModel& em : models) {
    if (!only.empty() &&
        ("," + only + ",").find("," + std::string(em.key) + ",") == std::string::npos) {
      continue;
    }
    PoseTrainOptions o;
    o.features = sets[em.set];
    o.pca_components = pca;
    o.depth_weight = em.depth_weight;
    o.intensity_weight = em.intensity_weight;
    o.c_grid = grid(c_grid, "--c-grid");
    o.gamma_factors = grid(gamma_grid, "--gamma-grid");
    PoseTrainReport r;
    const PoseModel m = PoseModel::train(data[3 * em.set], data[3 * em.set + 1], o, &r);
    std::cout << "\n"
              << em.name << ": " << pose_feature_count(sets[em.set]) << " features -> "
              << m.components() << " components; RBF";
    for (int a = 0; a < 3; ++a) {
      std::cout << " " << to_string(static_cast<PoseAngle>(a)) << " C "
                << r.chosen[static_cast<size_t>(a)].c << " gamma "
                << r.chosen[static_cast<size_t>(a)].gamma << " (cal MAE "
                << r.calibration_mae_deg[static_cast<size_t>(a)] << ")";
    }
    std::cout << "; trained in " << r.seconds << " s; predict "
              << predict_ms(m, data[3 * em.set + 2]) << " ms per head (median)\n"
              << format_pose_error_table(pose_error_table(m, data[3 * em.set + 2]));
  }
  if (!model_path.empty()) {
    const PoseModel m = PoseModel::read(model_path);
    const size_t s = !m.feature_options().intensity       ? 0
                     : m.feature_options().hog_cells == 8 ? 2
                                                          : 1;
    if (!(m.feature_options() == sets[s])) {
      throw Error(model_path + ": its feature options differ from pose_eval's; not scored");
    }
    std::cout << "\n"
              << model_path << " (" << m.description << "):\n"
              << format_pose_error_table(pose_error_table(m, data[3 * s + 2]));
  }
  if (yaw_experts) {
    // Coarse-to-fine yaw, as an experiment outside the model file: the intensity-only model as
    // the coarse stage, and one model per side trained on the samples with yaw beyond +-30 deg;
    // a coarse yaw beyond +-40 deg hands the yaw to that side's model. Fixed a priori (not tuned).
    PoseTrainOptions o;
    o.features = sets[1];
    o.pca_components = pca;
    o.depth_weight = 0.0;
    o.c_grid = grid(c_grid, "--c-grid");
    o.gamma_factors = grid(gamma_grid, "--gamma-grid");
    const auto side = [](const std::vector<PoseSample>& v, double sign) {
      std::vector<PoseSample> out;
      for (const PoseSample& s : v) {
        if (sign * s.angles_deg[0] >= 30.0) out.push_back(s);
      }
      return out;
    };
    const PoseModel coarse = PoseModel::train(data[3], data[4], o);
    const PoseModel pos = PoseModel::train(side(data[3], 1), side(data[4], 1), o);
    const PoseModel neg = PoseModel::train(side(data[3], -1), side(data[4], -1), o);
    for (int part = 1; part <= 2; ++part) {
      const std::vector<PoseSample>& ev = data[3 + static_cast<size_t>(part)];
      double e_coarse = 0, e_fine = 0;
      double band_c[3] = {0, 0, 0}, band_f[3] = {0, 0, 0};
      int band_n[3] = {0, 0, 0}, within_c = 0, within_f = 0;
      for (const PoseSample& s : ev) {
        const double g = coarse.predict(s.features, s.depth_m, s.measured_share).angles_deg[0];
        double y = g;
        if (g > 40) y = pos.predict(s.features, s.depth_m, s.measured_share).angles_deg[0];
        if (g < -40) y = neg.predict(s.features, s.depth_m, s.measured_share).angles_deg[0];
        const double ec = std::abs(g - s.angles_deg[0]), ef = std::abs(y - s.angles_deg[0]);
        e_coarse += ec;
        e_fine += ef;
        within_c += ec < kPoseWithinDeg ? 1 : 0;
        within_f += ef < kPoseWithinDeg ? 1 : 0;
        const int b = std::min(2, static_cast<int>(std::abs(s.angles_deg[0]) / 30.0));
        band_c[b] += ec;
        band_f[b] += ef;
        ++band_n[b];
      }
      const double n = std::max<double>(1.0, static_cast<double>(ev.size()));
      std::cout << "\nyaw experts on the " << (part == 1 ? "calibration" : "held-back")
                << " samples (" << ev.size() << "): yaw |error| coarse " << e_coarse / n << " deg ("
                << 100 * within_c / n << "% < 10), coarse-to-fine " << e_fine / n << " deg ("
                << 100 * within_f / n << "% < 10); by |yaw| band 0-30 / 30-60 / 60-90:";
      for (int b = 0; b < 3; ++b) {
        std::cout << " " << band_c[b] / std::max(1, band_n[b]) << " -> "
                  << band_f[b] / std::max(1, band_n[b]);
      }
      std::cout << "\n";
    }
  }
  std::cout << "\nseed (depth-verified-tracking-head-pose.txt, Table I; Kinect range images of "
               "the ETH set, not stereo): yaw 3.7/3.4, pitch 2.6/3.0 deg, 94.9% within 10 deg\n";
  return app::kExitSuccess;
}

}  // namespace

int main(int argc, char** argv) {
  return headloc::app::run_main(kProgram, [&] { return run(argc, argv); });
}
