// pose_cnn: an experiment beside the product. Trains the pose network (pose_net_train.h, the
// network headloc-train-pose --regressor cnn ships) on `pose_curve --render` sample files of
// feature set 8 (the 32 x 32 grey window itself, standardised: PoseFeatureOptions::pixels) and
// prints the mean |error| of yaw, pitch and roll on the evaluation file, overall and by distance,
// from the network alone at the given window (docs/pose.md, "Ninth pass", "Tenth pass").
//
//   pose_cnn --train A.yml.gz[,B.yml.gz] --eval dev.yml.gz [--set 8] [--epochs 24] [--batch 64]
//            [--rate 0.001] [--seed 1]
//
// The last quarter of the training persons validates: the epoch with the lowest validation yaw
// + pitch MAE is the one kept (early stopping; nothing is chosen on the evaluation file).
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include <boost/program_options.hpp>

#include "headloc/core/error.h"
#include "headloc/pose/pose_net_train.h"
#include "headloc/testing/pose_data.h"

namespace po = boost::program_options;

namespace {

using headloc::PoseSample;

struct Errors {
  std::array<double, 3> mae{0, 0, 0};
  int n = 0;
};

// Mean |error| per angle, all and by distance band (1: < 1.5 m, 2: < 2.5, 3: < 3.5, 4: beyond).
std::map<int, Errors> score(const headloc::PoseNet& net, const std::vector<PoseSample>& d) {
  std::map<int, Errors> out;
  const int n = net.input_side() * net.input_side();
  for (const PoseSample& s : d) {
    std::array<float, 5> p{};
    net.forward(s.features.ptr<float>(0) + (s.features.cols - n), p.data());
    const double z = s.depth_m;
    const int band = z < 1.5 ? 1 : z < 2.5 ? 2 : z < 3.5 ? 3 : 4;
    for (int key : {0, band}) {
      Errors& e = out[key];
      for (int a = 0; a < 3; ++a)
        e.mae[static_cast<std::size_t>(a)] += std::abs(
            static_cast<double>(p[static_cast<std::size_t>(a)]) * headloc::kPoseNetAngleScaleDeg -
            s.angles_deg[a]);
      ++e.n;
    }
  }
  for (auto& [k, e] : out)
    for (double& v : e.mae) v /= std::max(1, e.n);
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string train_path, eval_path;
    int set = 8;
    headloc::PoseNetTrainOptions net_options;
    net_options.epochs = 24;
    po::options_description desc("pose_cnn options");
    desc.add_options()("help,h", "print this help and exit")(
        "train", po::value(&train_path)->required(),
        "training sample files, comma-separated (pose_curve --render)")(
        "eval", po::value(&eval_path)->required(), "evaluation sample file")(
        "set", po::value(&set)->default_value(set), "feature set of the files (8: pixels)")(
        "epochs", po::value(&net_options.epochs)->default_value(net_options.epochs),
        "passes over the training samples")(
        "batch", po::value(&net_options.batch)->default_value(net_options.batch),
        "mini-batch size")("rate", po::value(&net_options.rate)->default_value(net_options.rate),
                           "Adam's learning rate")(
        "seed", po::value(&net_options.seed)->default_value(net_options.seed), "seed");
    po::variables_map vm;
    po::store(po::parse_command_line(argc, argv, desc), vm);
    if (vm.count("help")) {
      std::cout << desc << "\n";
      return 0;
    }
    po::notify(vm);
    const auto s = static_cast<std::size_t>(set);
    // --train A,B: the files' samples of the set, in turn (persons in order of appearance).
    std::vector<PoseSample> train_set;
    std::stringstream files(train_path);
    for (std::string file; std::getline(files, file, ',');) {
      auto sets = headloc::read_pose_samples(file);
      if (s >= sets.size())
        throw headloc::Error("pose_cnn: " + file + " has no feature set " + std::to_string(set));
      train_set.insert(train_set.end(), sets[s].begin(), sets[s].end());
    }
    const auto eval_sets = headloc::read_pose_samples(eval_path);
    if (s >= eval_sets.size())
      throw headloc::Error("pose_cnn: " + eval_path + " has no feature set " + std::to_string(set));
    // Persons in order of first appearance; the last quarter validates (no jittered copies).
    std::vector<int> persons;
    for (const PoseSample& p : train_set)
      if (std::find(persons.begin(), persons.end(), p.identity) == persons.end())
        persons.push_back(p.identity);
    const std::size_t fit_persons = persons.size() - persons.size() / 4;
    const std::vector<int> validating(persons.begin() + static_cast<std::ptrdiff_t>(fit_persons),
                                      persons.end());
    std::vector<PoseSample> fit, val;
    for (const PoseSample& p : train_set) {
      const bool v =
          std::find(validating.begin(), validating.end(), p.identity) != validating.end();
      if (v && p.jittered) continue;
      (v ? val : fit).push_back(p);
    }
    const std::vector<PoseSample>& eval = eval_sets[s];
    std::printf("fit %zu samples (%zu persons), validation %zu, evaluation %zu\n", fit.size(),
                fit_persons, val.size(), eval.size());
    headloc::PoseNetTrainReport report;
    const headloc::PoseNet net =
        headloc::train_pose_net(fit, val, net_options, &report, [](const std::string& line) {
          std::printf("%s\n", line.c_str());
          std::fflush(stdout);
        });
    const std::map<int, Errors> best_eval = score(net, eval);
    std::printf("evaluation at the best validation epoch (%d):\n", report.best_epoch + 1);
    const char* names[] = {"all", "1 m (0.7-1.5)", "2 m (1.5-2.5)", "3 m (2.5-3.5)",
                           "4 m (3.5-4.5)"};
    for (const auto& [k, e] : best_eval)
      std::printf("  %-14s n %4d  yaw %.2f  pitch %.2f  roll %.2f\n", names[k], e.n, e.mae[0],
                  e.mae[1], e.mae[2]);
    return 0;
  } catch (const std::exception& e) {
    std::cerr << "pose_cnn: " << e.what() << "\n";
    return 1;
  }
}
