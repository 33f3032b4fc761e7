// Training of the pose network (pose_net.h) with dlib's DNN (Debian's libdlib-dev): built only
// where CMake finds dlib (HEADLOC_HAVE_DLIB; headloc-train-pose's --regressor cnn needs it, the
// run time does not: the estimator runs the trained weights with its own forward pass).
//
// The network: 32 x 32 grey window -> conv 5x5x16 -> pool -> conv 3x3x32 -> pool -> conv 3x3x64
// -> pool -> fc 128 -> fc 5 (yaw, pitch, roll / 30 deg and the window's offset from the true head
// centre, x and y / 2 cm: PoseSample::window_offset_m), mean squared error (or Huber's loss:
// PoseNetTrainOptions::huber_delta_deg), Adam (beta 0.9,
// 0.999, weight decay 5e-4), mini-batches in an order shuffled by the seed, the learning rate
// divided by 10 after half the epochs. After each epoch the validation samples (held-out
// persons) are scored; the weights of the epoch with the lowest validation yaw + pitch mean
// |error| are returned (early stopping). Deterministic for a seed on one machine (dlib's
// initialisation draws from std::rand, seeded here).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/pose/pose_estimator.h"
#include "headloc/pose/pose_net.h"

namespace headloc {

struct PoseNetTrainOptions {
  int epochs = 24;      // 1..1000
  int batch = 64;       // 1..4096
  double rate = 1e-3;   // Adam's initial learning rate, > 0
  unsigned seed = 1;    // the shuffle's and the initialisation's
  int input_side = 32;  // the window's side (PoseFeatureOptions::hog_size with pixels)
  // 0: the mean squared error (the shipped models'); > 0: Huber's loss, squared under this many
  // degrees (and its share of the offsets' 2 cm unit: delta / 30 deg of it), linear beyond.
  double huber_delta_deg = 0.0;
  void validate() const;
};

struct PoseNetTrainReport {
  // Per epoch, the validation mean |error| of yaw, pitch and roll in degrees.
  std::vector<cv::Vec3d> validation_mae_deg;
  // Per epoch, the validation mean |offset error| (x and y, mm) of the window's offset.
  std::vector<double> validation_offset_mm;
  int best_epoch = -1;
  // dlib's own outputs on the validation samples at the best epoch (angles / 30 deg), the
  // converted network's must agree (tests/pose/pose_net_test.cc).
  std::vector<cv::Vec<float, 5>> validation_outputs;
  double seconds = 0.0;
};

// fit: the training samples (jittered copies included), validation: held-out persons' samples;
// every sample's features end in the input_side^2 standardised pixels (PoseFeatureOptions::pixels).
// progress (optional) gets a line per epoch. Throws Error on empty sets or short feature rows.
PoseNet train_pose_net(const std::vector<PoseSample>& fit,
                       const std::vector<PoseSample>& validation,
                       const PoseNetTrainOptions& options, PoseNetTrainReport* report = nullptr,
                       const std::function<void(const std::string&)>& progress = {});

}  // namespace headloc
