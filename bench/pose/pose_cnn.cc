// pose_cnn: an experiment, not the product. Does a small convolutional network on the grey head
// window (a learned descriptor) beat the shipped gradient histograms + kernel ridge on the same
// views? It reads `pose_curve --render` sample files of feature set 8 (the 32 x 32 grey window
// itself, standardised: PoseFeatureOptions::pixels), trains dlib's DNN (Debian's libdlib-dev;
// built only where CMake finds dlib) on the training file's persons and prints the mean |error|
// of yaw, pitch and roll on the evaluation file, overall and by distance (docs/pose.md, "Ninth
// pass").
//
//   pose_cnn --train A.yml.gz[,B.yml.gz] --eval dev.yml.gz [--set 8] [--epochs 30] [--batch 64]
//            [--rate 0.001] [--seed 1]
//
// The last quarter of the training persons validates: the epoch with the lowest validation yaw
// + pitch MAE is the one scored (early stopping; nothing is chosen on the evaluation file).
#include <dlib/dnn.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <boost/program_options.hpp>

#include "headloc/core/error.h"
#include "headloc/testing/pose_data.h"

namespace po = boost::program_options;

namespace {

using headloc::PoseSample;

constexpr int kSide = 32;
constexpr double kScaleDeg = 30.0;  // targets angle / 30, as the kernel ridge's

// 32 x 32 -> conv 5x5x16 -> pool -> conv 3x3x32 -> pool -> conv 3x3x64 -> pool -> fc 128 -> fc 3
// (about 2.9 M multiply-adds a window).
using Net = dlib::loss_mean_squared_multioutput<dlib::fc<
    3,
    dlib::relu<dlib::fc<
        128,
        dlib::max_pool<
            2, 2, 2, 2,
            dlib::relu<dlib::con<
                64, 3, 3, 1, 1,
                dlib::max_pool<2, 2, 2, 2,
                               dlib::relu<dlib::con<
                                   32, 3, 3, 1, 1,
                                   dlib::max_pool<2, 2, 2, 2,
                                                  dlib::relu<dlib::con<
                                                      16, 5, 5, 1, 1,
                                                      dlib::input<dlib::matrix<float>>>>>>>>>>>>>>>;

struct Data {
  std::vector<dlib::matrix<float>> x;
  std::vector<dlib::matrix<float>> y;
  std::vector<const PoseSample*> s;
};

void add(Data& d, const PoseSample& s) {
  // The depth cells first, then the window's pixels (PoseFeatureOptions::pixels).
  if (s.features.cols < kSide * kSide) throw headloc::Error("pose_cnn: not a 32 x 32 pixel set");
  dlib::matrix<float> m(kSide, kSide);
  const float* f = s.features.ptr<float>(0) + (s.features.cols - kSide * kSide);
  for (int r = 0; r < kSide; ++r)
    for (int c = 0; c < kSide; ++c) m(r, c) = f[r * kSide + c];
  dlib::matrix<float> t(3, 1);
  for (int a = 0; a < 3; ++a) t(a) = static_cast<float>(s.angles_deg[a] / kScaleDeg);
  d.x.push_back(std::move(m));
  d.y.push_back(std::move(t));
  d.s.push_back(&s);
}

struct Errors {
  std::array<double, 3> mae{0, 0, 0};
  int n = 0;
};

// Mean |error| per angle, all and by distance band (1: < 1.5 m, 2: < 2.5, 3: < 3.5, 4: beyond).
std::map<int, Errors> score(Net& net, const Data& d) {
  std::map<int, Errors> out;
  const std::vector<dlib::matrix<float>> pred = net(d.x, 256);
  for (std::size_t i = 0; i < d.x.size(); ++i) {
    const double z = d.s[i]->depth_m;
    const int band = z < 1.5 ? 1 : z < 2.5 ? 2 : z < 3.5 ? 3 : 4;
    for (int key : {0, band}) {
      Errors& e = out[key];
      for (int a = 0; a < 3; ++a)
        e.mae[static_cast<std::size_t>(a)] +=
            std::abs(static_cast<double>(pred[i](a)) * kScaleDeg - d.s[i]->angles_deg[a]);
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
    int set = 8, epochs = 30, batch = 64;
    double rate = 1e-3;
    unsigned seed = 1;
    po::options_description desc("pose_cnn options");
    desc.add_options()("help,h", "print this help and exit")(
        "train", po::value(&train_path)->required(),
        "training sample files, comma-separated (pose_curve --render)")(
        "eval", po::value(&eval_path)->required(), "evaluation sample file")(
        "set", po::value(&set)->default_value(set), "feature set of the files (8: pixels)")(
        "epochs", po::value(&epochs)->default_value(epochs), "passes over the training samples")(
        "batch", po::value(&batch)->default_value(batch), "mini-batch size")(
        "rate", po::value(&rate)->default_value(rate), "Adam's learning rate")(
        "seed", po::value(&seed)->default_value(seed), "shuffling seed");
    po::variables_map vm;
    po::store(po::parse_command_line(argc, argv, desc), vm);
    if (vm.count("help")) {
      std::cout << desc << "\n";
      return 0;
    }
    po::notify(vm);
    const auto s = static_cast<std::size_t>(set);
    // --train A,B: the files' samples of the set, in turn (persons in order of appearance).
    std::vector<std::vector<PoseSample>> train_sets(s + 1);
    std::stringstream files(train_path);
    for (std::string file; std::getline(files, file, ',');) {
      auto sets = headloc::read_pose_samples(file);
      if (s >= sets.size())
        throw headloc::Error("pose_cnn: " + file + " has no feature set " + std::to_string(set));
      train_sets[s].insert(train_sets[s].end(), sets[s].begin(), sets[s].end());
    }
    const auto eval_sets = headloc::read_pose_samples(eval_path);
    if (s >= eval_sets.size())
      throw headloc::Error("pose_cnn: " + eval_path + " has no feature set " + std::to_string(set));
    // Persons in order of first appearance; the last quarter validates (no jittered copies).
    std::vector<int> persons;
    for (const PoseSample& p : train_sets[s])
      if (std::find(persons.begin(), persons.end(), p.identity) == persons.end())
        persons.push_back(p.identity);
    const std::size_t fit_persons = persons.size() - persons.size() / 4;
    const std::vector<int> validating(persons.begin() + static_cast<std::ptrdiff_t>(fit_persons),
                                      persons.end());
    Data fit, val, eval;
    for (const PoseSample& p : train_sets[s]) {
      const bool v =
          std::find(validating.begin(), validating.end(), p.identity) != validating.end();
      if (v && p.jittered) continue;
      add(v ? val : fit, p);
    }
    for (const PoseSample& p : eval_sets[s]) add(eval, p);
    std::printf("fit %zu samples (%zu persons), validation %zu, evaluation %zu\n", fit.x.size(),
                fit_persons, val.x.size(), eval.x.size());

    Net net;
    dlib::dnn_trainer<Net, dlib::adam> trainer(net, dlib::adam(0.0005, 0.9, 0.999));
    trainer.set_learning_rate(rate);
    trainer.set_min_learning_rate(rate / 100);
    trainer.set_mini_batch_size(static_cast<unsigned long>(batch));
    trainer.be_quiet();
    std::mt19937 rng(seed);
    std::vector<std::size_t> order(fit.x.size());
    for (std::size_t i = 0; i < order.size(); ++i) order[i] = i;
    double best = 1e9;
    std::map<int, Errors> best_eval;
    int best_epoch = -1;
    for (int epoch = 0; epoch < epochs; ++epoch) {
      std::shuffle(order.begin(), order.end(), rng);
      std::vector<dlib::matrix<float>> bx, by;
      for (std::size_t k = 0; k < order.size(); ++k) {
        bx.push_back(fit.x[order[k]]);
        by.push_back(fit.y[order[k]]);
        if (bx.size() == static_cast<std::size_t>(batch) || k + 1 == order.size()) {
          trainer.train_one_step(bx, by);
          bx.clear();
          by.clear();
        }
      }
      trainer.get_net();  // sync the trainer's thread
      net.clean();
      if (epoch == epochs / 2) trainer.set_learning_rate(rate / 10);
      const std::map<int, Errors> v = score(net, val);
      const double key = v.at(0).mae[0] + v.at(0).mae[1];
      std::printf("epoch %2d  validation yaw %.2f pitch %.2f roll %.2f\n", epoch, v.at(0).mae[0],
                  v.at(0).mae[1], v.at(0).mae[2]);
      std::fflush(stdout);
      if (key < best) {
        best = key;
        best_epoch = epoch;
        best_eval = score(net, eval);
      }
    }
    std::printf("evaluation at the best validation epoch (%d):\n", best_epoch);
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
