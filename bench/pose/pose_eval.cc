// pose_eval: head pose on held-back identities (issue 13). Renders TRAIN-identity persons
// (identity000, identity001 mixed) and held-back persons (identity002, identity003), computes
// depth-only and depth+intensity features of the same views, trains one model on each, and
// prints the error tables (mean and sd of |error|, share within 10 deg, by distance and yaw
// band) of both, of the shipped model (--model) when given, and the time per head.
#include <algorithm>
#include <chrono>
#include <iostream>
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

int run(int argc, char** argv) {
  int train_people = 24, views = 40, eval_people = 12, pca = 24, threads = 2;
  std::uint64_t seed = 1;
  bool ideal_depth = false;
  std::string model_path, heads_dir = "data/heads", textures_dir = "data/faces";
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
      "model", po::value(&model_path), "also score this model (e.g. models/pose_default.yml)")(
      "heads", po::value(&heads_dir)->default_value(heads_dir), "head meshes")(
      "textures", po::value(&textures_dir)->default_value(textures_dir), "scene photos")(
      "threads", po::value(&threads)->default_value(threads), "render and disparity threads");
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm, std::string(kProgram) + " [options]")) {
    return app::kExitSuccess;
  }
  const HeadLibrary heads = load_head_library(heads_dir);
  SyntheticTextures textures = load_synthetic_textures(textures_dir);
  add_procedural_textures(textures);
  const auto say = [](const std::string& s) { std::cerr << kProgram << ": " << s << "\n"; };
  PoseFeatureOptions depth_only, with_intensity;
  with_intensity.intensity = true;
  const std::vector<PoseFeatureOptions> sets{depth_only, with_intensity};

  PoseDataOptions d;
  d.scene.threads = threads;
  d.views_per_person = views;
  d.seed = seed;
  d.ideal_depth = ideal_depth;
  const int cal_people = std::max(1, train_people / 4);
  d.people = train_people - cal_people;
  const PoseDataSet fit = make_pose_data(heads, textures, d, sets, say);
  d.first_person = d.people;
  d.people = cal_people;
  const PoseDataSet cal = make_pose_data(heads, textures, d, sets, say);
  d.base_identities = {2, 3};
  d.first_person = 100000;
  d.people = eval_people;
  const PoseDataSet ev = make_pose_data(heads, textures, d, sets, say);
  std::cout << "pose_eval (" << (ideal_depth ? "ideal depth" : "SAD stereo disparity")
            << "): " << fit.samples[0].size() << " training + " << cal.samples[0].size()
            << " calibration views (identities 0,1; " << fit.dropped + cal.dropped
            << " without features), " << ev.samples[0].size()
            << " held-back views (identities 2,3; " << ev.dropped << " without features)\n";
  const char* names[2] = {"depth only", "depth + intensity (HOG)"};
  for (size_t s = 0; s < sets.size(); ++s) {
    PoseTrainOptions o;
    o.features = sets[s];
    o.pca_components = pca;
    PoseTrainReport r;
    const PoseModel m = PoseModel::train(fit.samples[s], cal.samples[s], o, &r);
    std::cout << "\n"
              << names[s] << ": " << pose_feature_count(sets[s]) << " features -> "
              << m.components() << " components; RBF";
    for (int a = 0; a < 3; ++a) {
      std::cout << " " << to_string(static_cast<PoseAngle>(a)) << " C "
                << r.chosen[static_cast<size_t>(a)].c << " gamma "
                << r.chosen[static_cast<size_t>(a)].gamma;
    }
    std::cout << "; trained in " << r.seconds << " s; predict " << predict_ms(m, ev.samples[s])
              << " ms per head (median)\n"
              << format_pose_error_table(pose_error_table(m, ev.samples[s]));
  }
  if (!model_path.empty()) {
    const PoseModel m = PoseModel::read(model_path);
    const size_t s = m.feature_options().intensity ? 1 : 0;
    if (!(m.feature_options() == sets[s])) {
      throw Error(model_path + ": its feature options differ from pose_eval's; not scored");
    }
    std::cout << "\n"
              << model_path << " (" << m.description << "):\n"
              << format_pose_error_table(pose_error_table(m, ev.samples[s]));
  }
  std::cout << "\nseed (depth-verified-tracking-head-pose.txt, Table I; Kinect range images of "
               "the ETH set, not stereo): yaw 3.7/3.4, pitch 2.6/3.0 deg, 94.9% within 10 deg\n";
  return app::kExitSuccess;
}

}  // namespace

int main(int argc, char** argv) {
  return headloc::app::run_main(kProgram, [&] { return run(argc, argv); });
}
