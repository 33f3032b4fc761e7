// headloc-train-pose: renders heads of the TRAIN identities at known poses, trains the pose model
// (lib/pose), prints its evaluation on held-back identities and writes the model file.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/pose/pose_estimator.h"
#if HEADLOC_HAVE_DLIB
#include "headloc/pose/pose_net_train.h"
#endif
#include "headloc/testing/pose_data.h"
#include "headloc/testing/workcell_scene.h"

namespace {

using namespace headloc;
namespace fs = std::filesystem;
namespace po = boost::program_options;

constexpr const char* kProgram = "headloc-train-pose";

struct Args {
  fs::path out, heads = "../shared/data/ict-facekit/FaceXModel", textures = "data/faces";
  // 2880 persons (eleventh pass: 2160 fit + 720 calibration persons; 1440 in the tenth pass, 960
  // since the seventh), chosen on the development persons of TRAIN identities (docs/pose.md,
  // "Eleventh pass").
  int train_people = 2880, views = 12, eval_people = 60;
  std::uint64_t seed = 1;
  bool depth_only = false, ideal_depth = false, no_mirror = false;
  double depth_weight = 0.0;  // intensity only: chosen on the calibration persons (docs/pose.md)
  int pca = 64, threads = 2, identities_per_person = 3;
  std::string c_grid = "1,3,10", gamma_grid = "0.5,1,2";
  // Kernel ridge on 3000 centres (2000 until the seventh pass): as accurate as the SVRs on the
  // same samples, a fraction of the file and the time (docs/pose.md); the grids chosen on the
  // calibration persons, the basis size on the development persons.
  // The network on the grey window (tenth pass, docs/pose.md) where the build has dlib to train
  // it; kernel ridge otherwise.
#if HEADLOC_HAVE_DLIB
  std::string regressor = "cnn";
#else
  std::string regressor = "krr";
#endif
  // 8 epochs of 2880 persons: the steps of the tenth pass's 16 epochs of 1440 (docs/pose.md).
  int epochs = 8, batch = 64;
  double rate = 0.001;
  // cnn: Huber's delta per network, degrees (0: the squared error; the last value holds for the
  // networks after it).
  std::string huber = "0";
  std::vector<double> huber_deg;
  // cnn: networks averaged (network k trained on the persons of seed + k - 1, each like a run
  // with that --seed). Two since the twelfth pass, chosen on the development persons of TRAIN
  // identities (docs/pose.md, "Twelfth pass").
  int networks = 2;
  std::string combine;  // model files whose networks are joined without training
  std::string ridge_grid = "0.0000001,0.000001,0.00001,0.0001";
  int centres = 3000;
  double epsilon = 1.0;
  // Jittered copies of each fit view (its features at other head centres drawn like the
  // locator's error; calibration and evaluation views get none): docs/pose.md.
  int jitter = 4;
  bool yaw_experts = true;  // coarse-to-fine yaw (kernel ridge side experts); --no-yaw-experts
  bool align = true;        // window alignment (kernel ridge); --no-align
  std::string takeover_grid = "30,40,50";
  PoseFeatureOptions features;
  fs::path dump;
  int dump_views = 12;
};

// Left image with the true head centre, and the measured disparity in false colour (black:
// not measured), side by side.
void dump_view(const fs::path& dir, int index, const PoseView& v, const cv::Mat& measured) {
  cv::Mat left = v.scene.left.clone();
  const cv::Matx34d& p = v.scene.rig.P1;
  const cv::Vec3d c = v.center_true;
  cv::circle(left,
             {static_cast<int>(p(0, 0) * c[0] / c[2] + p(0, 2)),
              static_cast<int>(p(1, 1) * c[1] / c[2] + p(1, 2))},
             3, {0, 0, 255}, -1);
  cv::Mat d8, col;
  const cv::Mat finite = measured < 1e30;
  measured.convertTo(d8, CV_8U, 2.0);
  cv::applyColorMap(d8, col, cv::COLORMAP_JET);
  col.setTo(cv::Scalar::all(0), ~finite);
  // The head window (0.3 m) enlarged to the image's height, beside both.
  const double side = 0.3 * p(0, 0) / c[2];
  cv::Mat crop;
  cv::getRectSubPix(v.scene.left, cv::Size(static_cast<int>(side), static_cast<int>(side)),
                    cv::Point2f(static_cast<float>(p(0, 0) * c[0] / c[2] + p(0, 2)),
                                static_cast<float>(p(1, 1) * c[1] / c[2] + p(1, 2))),
                    crop);
  cv::resize(crop, crop, cv::Size(left.rows, left.rows));
  // The depth features (true disparity) as grey cells, -1 black .. +1 white.
  const auto f = extract_pose_features(measured, {}, {}, PoseCamera::from_rig(v.scene.rig),
                                       v.center_given, PoseFeatureOptions{});
  if (f) {
    const int inner = static_cast<int>(std::lround(std::sqrt(f->values.cols)));
    cv::Mat g = f->values.reshape(1, inner) * 127.5 + 127.5, g8, g3;
    g.convertTo(g8, CV_8U);
    cv::resize(g8, g8, cv::Size(left.rows / 2, left.rows / 2), 0, 0, cv::INTER_NEAREST);
    cv::cvtColor(g8, g3, cv::COLOR_GRAY2BGR);
    g3.copyTo(crop(cv::Rect(0, 0, g3.cols, g3.rows)));
  }
  cv::Mat both;
  cv::hconcat(std::vector<cv::Mat>{left, col, crop}, both);
  char name[64];
  std::snprintf(name, sizeof name, "view%03d_y%+03.0f_p%+03.0f_r%+03.0f_z%.1f.png", index,
                v.angles_deg[0], v.angles_deg[1], v.angles_deg[2], c[2]);
  cv::imwrite((dir / name).string(), both);
}

// The items of a comma-separated list, as typed.
std::vector<std::string> split_list(const std::string& text) {
  std::vector<std::string> items;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) items.push_back(item);
  return items;
}

std::vector<double> parse_number_list(const std::string& text, const char* option) {
  std::vector<double> v;
  for (const std::string& item : split_list(text)) {
    size_t used = 0;
    double x = 0;
    try {
      x = std::stod(item, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (used == 0 || used != item.size()) {
      throw OptionError(std::string(option) + " = '" + text + "': expected numbers like 10,100");
    }
    v.push_back(x);
  }
  if (v.empty()) throw OptionError(std::string(option) + " = '" + text + "': empty");
  return v;
}

// The identity lists and the output as typed (Args holds them parsed).
struct TypedArgs {
  std::string train_ids = "0,1,4-25", eval_ids = "2,3,26-29";
  std::string out;
  bool no_yaw_experts = false, no_align = false;
};

po::options_description describe_options(Args& a, TypedArgs& t) {
  std::string& train_ids = t.train_ids;
  std::string& eval_ids = t.eval_ids;
  std::string& out = t.out;
  bool& no_yaw_experts = t.no_yaw_experts;
  bool& no_align = t.no_align;
  po::options_description desc("Options");
  desc.add_options()("out", po::value(&out)->required(), "model file to write (YAML)")(
      "heads", po::value<std::string>()->default_value(a.heads.string()),
      "folder of head meshes (generic_neutral_mesh.obj.gz, identity*.obj.gz)")(
      "textures", po::value<std::string>()->default_value(a.textures.string()),
      "folder of the scene photos (heads/, posters/, textures/)")(
      "train-identities", po::value(&train_ids)->default_value(train_ids),
      "identities the training persons mix (indices into identity*.obj.gz, sorted)")(
      "eval-identities", po::value(&eval_ids)->default_value(eval_ids),
      "identities the held-back evaluation persons mix (never in training)")(
      "train-people", po::value(&a.train_people)->default_value(a.train_people),
      "training persons (the last quarter calibrates the parameter search and the confidence)")(
      "views", po::value(&a.views)->default_value(a.views), "views per person")(
      "eval-people", po::value(&a.eval_people)->default_value(a.eval_people),
      "held-back persons for the printed evaluation (0: none)")(
      "seed", po::value(&a.seed)->default_value(a.seed), "seed of everything drawn")(
      "ideal-depth", po::bool_switch(&a.ideal_depth),
      "features from the renderer's exact disparity (an ideal depth camera) instead of the SAD "
      "engine's: what the method does without stereo noise")(
      "depth-weight", app::value_with_default(&a.depth_weight),
      "weight of the depth features beside the intensity ones (0: intensity only, the default; "
      "1: both blocks equal)")("no-mirror", po::bool_switch(&a.no_mirror),
                               "do not add the mirror image of each training and calibration view")(
      "depth-only", po::bool_switch(&a.depth_only),
      "depth features only (the seed's); default: depth + the left image's gradient histograms")(
      "pca", po::value(&a.pca)->default_value(a.pca), "PCA components")(
      "identities-per-person",
      po::value(&a.identities_per_person)->default_value(a.identities_per_person),
      "each person mixes this many of the identities, drawn per person (0: all)")(
      "hog-mask", po::bool_switch(&a.features.hog_mask),
      "paint the background (measured depth behind the face) flat before the HOG")(
      "c-grid", po::value(&a.c_grid)->default_value(a.c_grid), "SVR C values searched")(
      "gamma-grid", po::value(&a.gamma_grid)->default_value(a.gamma_grid),
      "RBF gamma factors searched (gamma = factor / components)")(
      "regressor", po::value(&a.regressor)->default_value(a.regressor),
      "cnn (a small network on the 32 x 32 grey window, trained with dlib; the default where "
      "the build has dlib), krr (kernel ridge on one shared basis of --centres samples on the "
      "window's gradient histograms) or svr (three EPS-SVRs)")(
      "epochs", po::value(&a.epochs)->default_value(a.epochs),
      "cnn: passes over the training views (the epoch best on the calibration persons is kept)")(
      "batch", po::value(&a.batch)->default_value(a.batch), "cnn: mini-batch size")(
      "huber", po::value(&a.huber)->default_value(a.huber),
      "cnn: D1,D2,...: network k's loss: 0 the mean squared error, > 0 Huber's loss, squared "
      "under Dk degrees and linear beyond (the last value holds for the networks after it)")(
      "rate", app::value_with_default(&a.rate), "cnn: Adam's initial learning rate")(
      "networks", po::value(&a.networks)->default_value(a.networks),
      "cnn: networks whose outputs are averaged; network k is trained on the persons and views "
      "of --seed + k - 1 (the same network as a run with that seed), the first one alone gives "
      "the confidence and the window's first move")(
      "combine", po::value(&a.combine),
      "A,B,...: no training; write to --out model A with the networks of B, ... added (all "
      "network models of the same window), as --networks does")(
      "centres", po::value(&a.centres)->default_value(a.centres), "kernel ridge basis size")(
      "ridge-grid", po::value(&a.ridge_grid)->default_value(a.ridge_grid),
      "kernel ridge lambdas searched per angle")("epsilon", app::value_with_default(&a.epsilon),
                                                 "SVR insensitive tube, degrees")(
      "grid", po::value(&a.features.grid)->default_value(a.features.grid),
      "cells per side of the head window")(
      "border", po::value(&a.features.border)->default_value(a.features.border),
      "rings of cells left out")("window", app::value_with_default(&a.features.window_m),
                                 "head window side, metres")(
      "depth-range", app::value_with_default(&a.features.depth_range_m),
      "relative depth normalisation, metres (clipped at +-1 of it)")(
      "threads", po::value(&a.threads)->default_value(a.threads), "render and disparity threads")(
      "no-yaw-experts", po::bool_switch(&no_yaw_experts),
      "kernel ridge: no coarse-to-fine yaw (by default one expert per side on the same basis, "
      "kept when it beats the coarse yaw on the calibration persons; docs/pose.md)")(
      "no-align", po::bool_switch(&no_align),
      "kernel ridge: no window alignment (by default two more weight vectors on the same basis "
      "predict the window's offset from the head centre and the estimator looks again at the "
      "moved window; kept when it beats the given centre on the calibration persons)")(
      "takeover-grid", po::value(&a.takeover_grid)->default_value(a.takeover_grid),
      "yaw experts: the takeover |yaw| values searched, deg")(
      "jitter", po::value(&a.jitter)->default_value(a.jitter),
      "jittered copies of each training view: its features at other head centres, truth + "
      "N(0, 1.5 cm) (the locator's error; 0..16); calibration persons get none")(
      "dump-views", po::value<std::string>(),
      "write the first 12 training views (left image, measured disparity) as PNG into this folder");
  return desc;
}

// The model file's description: how it was made.
std::string model_description(const Args& a, const std::string& train_ids,
                              const PoseTrainReport& report) {
  std::ostringstream d;
  d << kProgram << " --train-people " << a.train_people << " --views " << a.views << " --seed "
    << a.seed << " --pca " << a.pca << (a.depth_only ? " --depth-only" : "")
    << (a.no_mirror ? " --no-mirror" : "") << " --depth-weight " << a.depth_weight
    << (a.ideal_depth ? " --ideal-depth" : "") << " --grid " << a.features.grid << " --border "
    << a.features.border << " --window " << a.features.window_m << " --depth-range "
    << a.features.depth_range_m << (a.features.hog_mask ? " --hog-mask" : "")
    << " --identities-per-person " << a.identities_per_person << " --regressor " << a.regressor;
  d << " --jitter " << a.jitter;
  d << (a.yaw_experts && a.regressor == "krr" ? " --takeover-grid " + a.takeover_grid
                                              : std::string(" --no-yaw-experts"));
  if (a.regressor == "svr" || (a.regressor == "krr" && !a.align)) d << " --no-align";
  if (a.regressor == "cnn") {
    d << " --epochs " << a.epochs << " --batch " << a.batch << " --rate " << a.rate;
    if (a.networks > 1) d << " --networks " << a.networks;
    if (std::any_of(a.huber_deg.begin(), a.huber_deg.end(), [](double h) { return h > 0; })) {
      d << " --huber " << a.huber;
    }
  } else if (a.regressor == "krr") {
    d << " --centres " << a.centres << " --ridge-grid " << a.ridge_grid;
  } else {
    d << " --c-grid " << a.c_grid << " --epsilon " << a.epsilon;
  }
  d << " --gamma-grid " << a.gamma_grid << " --train-identities " << train_ids << "; "
    << report.train_samples << " + " << report.calibration_samples << " samples";
  for (int i = 0; i < 3 && a.regressor != "cnn"; ++i) {
    const PoseSvrParams& p = report.chosen[static_cast<size_t>(i)];
    d << "; " << to_string(static_cast<PoseAngle>(i)) << (a.regressor == "krr" ? " lambda " : " C ")
      << p.c << " gamma " << p.gamma;
  }
  return d.str();
}

void print_training(const Args& a, const PoseModel& model, const PoseTrainReport& report,
                    int dropped) {
  std::cout << "model: " << a.out.string() << "\n"
            << "training: " << report.train_samples << " samples, calibration "
            << report.calibration_samples << " (" << dropped << " views without features), PCA "
            << model.components() << " components keep "
            << std::lround(100 * report.explained_variance) << "% of the variance, "
            << std::lround(report.seconds) << " s to train\n";
  for (int i = 0; i < 3; ++i) {
    const PoseSvrParams& p = report.chosen[static_cast<size_t>(i)];
    std::cout << "  " << to_string(static_cast<PoseAngle>(i)) << ": ";
    if (model.regressor() != PoseRegressor::kCnn) {
      std::cout << "RBF " << (model.regressor() == PoseRegressor::kKernelRidge ? "lambda " : "C ")
                << p.c << " gamma " << p.gamma << ", ";
    }
    std::cout << "calibration MAE " << report.calibration_mae_deg[static_cast<size_t>(i)]
              << " deg\n";
  }
  if (report.yaw_takeover_deg > 0) {
    std::cout << "  yaw experts: lambda " << report.yaw_expert_lambda << ", takeover "
              << report.yaw_takeover_deg << " deg; calibration yaw MAE "
              << report.coarse_yaw_mae_deg << " deg coarse only\n";
  }
  if (model.aligns()) {
    std::cout << "  window alignment: calibration |offset| " << report.offset_given_mm
              << " mm at the given centre, " << report.offset_aligned_mm << " mm aligned\n";
  }
  std::cout << "  regressor: " << model.regressor_summary() << "\n";
}

// The training options from the command line; everything but the network (trained after the
// rendering) is checked here, before it.
PoseTrainOptions train_options_from(const Args& a) {
  PoseTrainOptions train_options;
  train_options.features = a.features;
  train_options.features.intensity = !a.depth_only;
  train_options.depth_weight = a.depth_only ? 1.0 : a.depth_weight;
  train_options.pca_components = a.pca;
  train_options.c_grid = parse_number_list(a.c_grid, "--c-grid");
  train_options.gamma_factors = parse_number_list(a.gamma_grid, "--gamma-grid");
  require_option(a.regressor == "svr" || a.regressor == "krr" || a.regressor == "cnn",
                 "--regressor", a.regressor, "cnn, krr or svr");
#if !HEADLOC_HAVE_DLIB
  require_option(a.regressor != "cnn", "--regressor", a.regressor,
                 "krr or svr: this build has no dlib to train a network (apt-get install "
                 "libdlib-dev, then configure again)");
#endif
  train_options.regressor = a.regressor == "krr"   ? PoseRegressor::kKernelRidge
                            : a.regressor == "cnn" ? PoseRegressor::kCnn
                                                   : PoseRegressor::kSvr;
  if (a.regressor == "cnn") {
    // The network reads the window's pixels; the gradient histograms are not computed.
    train_options.features.intensity = true;
    train_options.features.pixels = true;
    train_options.features.hog_size = 32;
  }
  train_options.centres = a.centres;
  train_options.ridge_grid = parse_number_list(a.ridge_grid, "--ridge-grid");
  train_options.epsilon_deg = a.epsilon;
  // The experts are a kernel ridge feature; the SVRs keep the coarse yaw.
  train_options.yaw_experts = a.yaw_experts && a.regressor == "krr";
  train_options.yaw_takeover_grid = parse_number_list(a.takeover_grid, "--takeover-grid");
  train_options.window_alignment = a.align && a.regressor == "krr";
  PoseTrainOptions early = train_options;
  if (early.regressor == PoseRegressor::kCnn) early.regressor = PoseRegressor::kKernelRidge;
  early.validate();
  return train_options;
}

using Say = std::function<void(const std::string&)>;

// --regressor cnn: the network on the fit views, the calibration persons validating.
// network: 1..--networks (its loss).
PoseNet train_network(const Args& a, int network, std::uint64_t seed,
                      const std::vector<PoseSample>& fit, const std::vector<PoseSample>& cal,
                      const Say& say) {
#if HEADLOC_HAVE_DLIB
  PoseNetTrainOptions net_options;
  net_options.epochs = a.epochs;
  net_options.batch = a.batch;
  net_options.rate = a.rate;
  net_options.huber_delta_deg =
      a.huber_deg.at(std::min(a.huber_deg.size(), static_cast<size_t>(network)) - 1);
  net_options.seed = static_cast<unsigned>(seed);
  net_options.validate();
  say("training the network on " + std::to_string(fit.size()) +
      " views, the calibration persons' " + std::to_string(cal.size()) + " validating");
  PoseNetTrainReport net_report;
  PoseNet net = train_pose_net(fit, cal, net_options, &net_report, say);
  say("best epoch " + std::to_string(net_report.best_epoch + 1));
  return net;
#else
  (void)a, (void)network, (void)seed, (void)fit, (void)cal, (void)say;
  throw OptionError("--regressor cnn needs a build with dlib");  // train_options_from refused it
#endif
}

// The fit persons (with their jittered copies) and the calibration persons of one seed.
struct TrainingViews {
  PoseDataSet fit, cal;
};

TrainingViews render_training_views(
    const Args& a, std::uint64_t seed, const HeadLibrary& heads, const SyntheticTextures& textures,
    const PoseFeatureOptions& features, PoseDataOptions data, const Say& say,
    const std::function<void(const PoseView&, const cv::Mat&)>& on_view) {
  data.seed = seed;
  const int calibration_people = std::max(1, a.train_people / 4);
  data.first_person = 0;
  data.people = a.train_people - calibration_people;
  data.jitter_copies = a.jitter;
  say("rendering " + std::to_string(data.people) + " training persons x " +
      std::to_string(a.views) + " views (seed " + std::to_string(seed) + ")");
  TrainingViews v;
  v.fit = make_pose_data(heads, textures, data, {features}, say, on_view);
  data.first_person = data.people;
  data.people = calibration_people;
  data.jitter_copies = 0;  // calibration and evaluation score the views as the locator gives them
  say("rendering " + std::to_string(data.people) + " calibration persons x " +
      std::to_string(a.views) + " views");
  v.cal = make_pose_data(heads, textures, data, {features}, say);
  return v;
}

// The run-time estimator on each held-back view (with a model that aligns: its second look at
// the moved window; the first window's figures beside them), printed as tables.
void print_held_back(const PoseModel& model, const HeadLibrary& heads,
                     const SyntheticTextures& textures, const PoseDataOptions& data,
                     const std::string& eval_ids, const Say& say) {
  const PoseViewScores ev = score_pose_views(model, heads, textures, data, say);
  std::cout << "evaluation on held-back identities " << eval_ids << " (" << ev.views.size()
            << " views, " << ev.rendered - static_cast<int>(ev.views.size())
            << " without features); mean/sd of |error| in deg"
            << (model.aligns() ? ", aligned window" : "")
            << (model.regressor() == PoseRegressor::kCnn ? ", mirror mean" : "") << ":\n"
            << format_pose_error_table(pose_error_table(ev.views, ev.aligned));
  if (model.aligns()) {
    std::cout << "the same views, first window only (no alignment, no mirror mean):\n"
              << format_pose_error_table(pose_error_table(ev.views, ev.first));
  }
}

// --combine A,B,...: model A with the networks of the others added, written to --out.
int combine_models(const Args& a) {
  std::vector<std::string> files = split_list(a.combine);
  std::erase(files, std::string());
  require_option(files.size() >= 2, "--combine", a.combine, "two or more model files, A,B,...");
  PoseModel model = PoseModel::read(files[0]);
  require_option(model.regressor() == PoseRegressor::kCnn, "--combine", files[0],
                 "a network model (regressor cnn)");
  std::string description = model.description;
  for (size_t i = 1; i < files.size(); ++i) {
    const PoseModel more = PoseModel::read(files[i]);
    require_option(more.regressor() == PoseRegressor::kCnn, "--combine", files[i],
                   "a network model (regressor cnn)");
    for (int k = 0; k < more.networks(); ++k) model.add_network(more.network_at(k));
    description += "; with the networks of (" + more.description + ")";
  }
  model.description = description;
  model.write(a.out);
  std::cout << "model: " << a.out.string() << ", " << model.networks() << " networks\n"
            << "  regressor: " << model.regressor_summary() << "\n";
  return app::kExitSuccess;
}

int run(int argc, char** argv) {
  Args a;
  TypedArgs typed;
  const std::string& train_ids = typed.train_ids;
  const std::string& eval_ids = typed.eval_ids;
  po::options_description desc = describe_options(a, typed);
  po::variables_map vm;
  if (!app::parse_command_line(argc, argv, desc, vm,
                               std::string(kProgram) + " --out MODEL [options]")) {
    return app::kExitSuccess;
  }
  a.out = typed.out;
  a.yaw_experts = !typed.no_yaw_experts;
  a.align = !typed.no_align;
  a.heads = vm["heads"].as<std::string>();
  a.textures = vm["textures"].as<std::string>();
  if (vm.count("dump-views")) {
    a.dump = vm["dump-views"].as<std::string>();
    fs::create_directories(a.dump);
  }
  require_option(a.train_people >= 4, "--train-people", std::to_string(a.train_people), ">= 4");
  require_option(a.views >= 1, "--views", std::to_string(a.views), ">= 1");
  require_option(a.eval_people >= 0, "--eval-people", std::to_string(a.eval_people), ">= 0");
  // The ensemble is the network's: the other regressors train one model unless told otherwise.
  if (a.regressor != "cnn" && vm["networks"].defaulted()) a.networks = 1;
  require_option(a.networks >= 1 && (a.networks == 1 || a.regressor == "cnn"), "--networks",
                 std::to_string(a.networks), ">= 1, and 1 unless --regressor cnn");
  a.huber_deg = parse_number_list(a.huber, "--huber");
  for (double h : a.huber_deg) {
    require_option(h >= 0 && std::isfinite(h), "--huber", a.huber,
                   "values >= 0 (0: the mean squared error)");
  }
  if (!a.combine.empty()) return combine_models(a);
  const std::vector<int> tids = parse_identity_list(train_ids, "--train-identities");
  const std::vector<int> eids = parse_identity_list(eval_ids, "--eval-identities");
  for (int t : tids) {
    for (int e : eids) {
      require_option(t != e, "--eval-identities", eval_ids,
                     "identities not among --train-identities (" + train_ids + ")");
    }
  }

  const HeadLibrary heads = load_head_library(a.heads, kIctHeadVertices);
  const SyntheticTextures textures = load_workcell_textures(a.textures);
  PoseTrainOptions train_options = train_options_from(a);
  const auto say = [](const std::string& s) { std::cerr << kProgram << ": " << s << "\n"; };

  PoseDataOptions data;
  data.scene.threads = a.threads;
  data.base_identities = tids;
  data.views_per_person = a.views;
  data.mirror = !a.no_mirror;
  data.seed = a.seed;  // each network's rendering sets its own
  data.scene.identities_per_person = a.identities_per_person;
  data.ideal_depth = a.ideal_depth;
  int dumped = 0;
  const auto on_view = [&](const PoseView& v, const cv::Mat& measured) {
    if (!a.dump.empty() && dumped < a.dump_views) dump_view(a.dump, dumped++, v, measured);
  };
  TrainingViews views =
      render_training_views(a, a.seed, heads, textures, train_options.features, data, say, on_view);

  PoseTrainReport report;
  PoseNet net;  // --regressor cnn: outlives train_options.network
  if (a.regressor == "cnn") {
    net = train_network(a, 1, a.seed, views.fit.samples[0], views.cal.samples[0], say);
    train_options.network = &net;
  }
  train_options.validate();
  PoseModel model =
      PoseModel::train(views.fit.samples[0], views.cal.samples[0], train_options, &report, say);
  const int dropped = views.fit.dropped + views.cal.dropped;
  views = {};  // the next network's views replace these
  for (int k = 2; k <= a.networks; ++k) {
    // Network k: the persons, views and initial weights of --seed + k - 1, as a run with that
    // seed would train it.
    const std::uint64_t seed = a.seed + static_cast<std::uint64_t>(k - 1);
    say("network " + std::to_string(k) + " of " + std::to_string(a.networks) + " (seed " +
        std::to_string(seed) + ")");
    const TrainingViews more =
        render_training_views(a, seed, heads, textures, train_options.features, data, say, {});
    model.add_network(train_network(a, k, seed, more.fit.samples[0], more.cal.samples[0], say));
  }
  model.description = model_description(a, train_ids, report);
  model.write(a.out);
  print_training(a, model, report, dropped);
  if (a.eval_people > 0) {
    data.base_identities = eids;
    data.mirror = false;  // the evaluation scores the rendered views only
    data.first_person = 100000;
    data.people = a.eval_people;
    say("rendering " + std::to_string(a.eval_people) + " held-back persons (identities " +
        eval_ids + ")");
    print_held_back(model, heads, textures, data, eval_ids, say);
  }
  return app::kExitSuccess;
}

}  // namespace

int main(int argc, char** argv) {
  return headloc::app::run_main(kProgram, [&] { return run(argc, argv); });
}
