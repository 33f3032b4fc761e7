// A small convolutional network on the grey head window (docs/pose.md, "Tenth pass"): the pose
// regressor learned from the window's pixels (PoseFeatureOptions::pixels: the 32 x 32 grey window,
// standardised) instead of gradient histograms and kernel ridge.
//
// Layers, in order: for each convolution a "same" convolution (stride 1, zero padding size / 2,
// a bias per filter: cross-correlation, as dlib, Caffe and PyTorch compute it), a ReLU and a 2 x 2
// max pool of stride 2 (odd sizes drop their last row and column); then the dense layers, each
// but the last followed by a ReLU. The last dense layer's outputs are the network's (the pose
// model reads yaw, pitch and roll / 30 deg).
//
// Stored layout (the model file; the layout dlib and PyTorch use): a convolution's weights are
// filters x (inputs * size * size) in the order [filter][input channel][row][column]; a dense
// layer's weights are outputs x inputs, the inputs of the first one being the last pool's output
// flattened as [channel][row][column]. forward_reference computes on that layout with plain
// loops; forward() on a run-time layout (channels last, prepare()) with AVX2 + FMA where the
// processor has them: the same sums in another order, so the two differ by float rounding only
// (tests/pose/pose_net_test.cc).
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/core/error.h"

namespace headloc {

// A pose network's outputs: yaw, pitch, roll / kPoseNetAngleScaleDeg, then (a network that
// aligns the window: 5 outputs) the window's offset from the true head centre, x and y /
// kPoseNetOffsetScaleCm.
inline constexpr double kPoseNetAngleScaleDeg = 30.0;
inline constexpr double kPoseNetOffsetScaleCm = 2.0;

struct PoseNetConv {
  int filters = 0, size = 0;  // output channels; kernel side (odd, 1..7)
  cv::Mat weights;            // filters x (inputs * size * size) CV_32F
  cv::Mat bias;               // 1 x filters CV_32F
};

struct PoseNetDense {
  cv::Mat weights;  // outputs x inputs CV_32F
  cv::Mat bias;     // 1 x outputs CV_32F
};

// Which vector instructions PoseNet::forward may use (tests compare each with the reference).
enum class PoseNetSimd { kBest, kAvx2, kPlain };

class PoseNet {
 public:
  PoseNet() = default;
  // Zero weights of the given shape: input_side x input_side x 1 -> conv (filters, size) ... ->
  // dense outputs ... (the last is the network's output). Throws Error on an impossible shape.
  PoseNet(int input_side, const std::vector<std::pair<int, int>>& conv,
          const std::vector<int>& dense);

  bool empty() const { return dense_.empty(); }
  int input_side() const { return input_side_; }
  int outputs() const { return dense_.empty() ? 0 : dense_.back().weights.rows; }
  // Channels, rows and columns of the last pool's output (the first dense layer's input).
  int flat_inputs() const;
  long long multiply_adds() const;  // per window
  std::string summary() const;      // e.g. "32x32 conv5x16 conv3x32 conv3x64 fc128 fc3"

  // The layers, writable until prepare() (which the read and the constructor call; call it again
  // after changing weights).
  std::vector<PoseNetConv>& conv() { return conv_; }
  std::vector<PoseNetDense>& dense() { return dense_; }
  const std::vector<PoseNetConv>& conv() const { return conv_; }
  const std::vector<PoseNetDense>& dense() const { return dense_; }
  // Checks the shapes and finiteness (throws Error with what is wrong) and builds the run-time
  // layout forward() needs.
  void prepare();

  // in: input_side^2 floats, row-major; out: outputs() floats.
  void forward_reference(const float* in, float* out) const;
  // simd: kBest takes AVX-512 for convolutions of 16, 32, 48 or 64 filters, else AVX2 + FMA,
  // where the processor has them (run-time check; HEADLOC_SIMD=avx2 or generic in the
  // environment narrows it to kAvx2 or kPlain); kAvx2 never AVX-512; kPlain neither (plain
  // loops on the run-time layout). AVX-512 and AVX2 give the same floats (the same order of
  // fused multiply-adds); kPlain's differ by rounding.
  void forward(const float* in, float* out, PoseNetSimd simd = PoseNetSimd::kBest) const;

  // FileStorage: the map this writes inside an open FileStorage ("{" ... "}" by the caller's key).
  void write(cv::FileStorage& fs) const;
  // Reads such a map; bad makes the caller's FileError for a missing or inconsistent field.
  static PoseNet read(const cv::FileNode& node,
                      const std::function<FileError(const std::string&)>& bad);

 private:
  int input_side_ = 0;
  std::vector<PoseNetConv> conv_;
  std::vector<PoseNetDense> dense_;
  // Run-time layout (prepare()): per convolution [row][column][input][filter] with the filters
  // padded to a multiple of 8; per dense layer [input][output] padded likewise, the first one's
  // inputs in the channels-last order of the last pool; the biases padded likewise (their size
  // is the padded count).
  std::vector<std::vector<float>> conv_rt_, dense_rt_, conv_bias_rt_, dense_bias_rt_;
};

}  // namespace headloc
