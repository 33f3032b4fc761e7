#include "headloc/pose/pose_net_train.h"

#include <dlib/dnn.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <numeric>
#include <random>
#include <sstream>

#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr double kScaleDeg = kPoseNetAngleScaleDeg;
constexpr int kOutputs = 5;

// Huber's loss on every output (squared under delta, linear beyond it: the mean squared error's
// pull of a few large errors cut to delta), averaged over the mini-batch like dlib's
// loss_mean_squared_multioutput_ (whose interface this follows).
class HuberMultioutputLoss {
 public:
  using training_label_type = dlib::matrix<float>;
  using output_label_type = dlib::matrix<float>;

  template <typename SubType, typename LabelIterator>
  void to_label(const dlib::tensor& input_tensor, const SubType& sub, LabelIterator iter) const {
    const dlib::tensor& out = sub.get_output();
    DLIB_CASSERT(out.nr() == 1 && out.nc() == 1 && input_tensor.num_samples() == out.num_samples());
    const float* p = out.host();
    for (long i = 0; i < out.num_samples(); ++i, p += out.k()) *iter++ = dlib::mat(p, out.k(), 1);
  }

  template <typename ConstLabelIterator, typename Subnet>
  double compute_loss_value_and_gradient(const dlib::tensor& input_tensor, ConstLabelIterator truth,
                                         Subnet& sub) const {
    const dlib::tensor& out = sub.get_output();
    dlib::tensor& grad = sub.get_gradient_input();
    DLIB_CASSERT(input_tensor.num_samples() == out.num_samples() && out.nr() == 1 &&
                 out.nc() == 1 && grad.k() == out.k());
    const double scale = 1.0 / static_cast<double>(out.num_samples());
    const auto d = static_cast<float>(delta);
    double loss = 0.0;
    float* g = grad.host_write_only();
    const float* o = out.host();
    for (long i = 0; i < out.num_samples(); ++i, ++truth) {
      const dlib::matrix<float>& y = *truth;
      DLIB_CASSERT(y.nr() == out.k() && y.nc() == 1);
      for (long j = 0; j < out.k(); ++j) {
        const float r = *o++ - y(j, 0);
        const float a = std::abs(r);
        loss += scale * (a <= d ? 0.5 * static_cast<double>(r * r)
                                : static_cast<double>(d) *
                                      (static_cast<double>(a) - 0.5 * static_cast<double>(d)));
        *g++ = static_cast<float>(scale) * std::clamp(r, -d, d);
      }
    }
    return loss;
  }

  // The threshold in output units (angles / 30 deg, offsets / 2 cm).
  double delta = 1.0;

  friend void serialize(const HuberMultioutputLoss& l, std::ostream& out) {
    dlib::serialize("HuberMultioutputLoss", out);
    dlib::serialize(l.delta, out);
  }
  friend void deserialize(HuberMultioutputLoss& l, std::istream& in) {
    std::string version;
    dlib::deserialize(version, in);
    if (version != "HuberMultioutputLoss") {
      throw dlib::serialization_error("unexpected version: " + version);
    }
    dlib::deserialize(l.delta, in);
  }
};

// The layers of pose_net_train.h below the loss, top first.
template <typename Input>
using Conv1 = dlib::max_pool<2, 2, 2, 2, dlib::relu<dlib::con<16, 5, 5, 1, 1, Input>>>;
template <typename Input>
using Conv2 = dlib::max_pool<2, 2, 2, 2, dlib::relu<dlib::con<32, 3, 3, 1, 1, Conv1<Input>>>>;
template <typename Input>
using Conv3 = dlib::max_pool<2, 2, 2, 2, dlib::relu<dlib::con<64, 3, 3, 1, 1, Conv2<Input>>>>;
template <typename Input>
using Body = dlib::fc<kOutputs, dlib::relu<dlib::fc<128, Conv3<Input>>>>;
using SquaredNet = dlib::loss_mean_squared_multioutput<Body<dlib::input<dlib::matrix<float>>>>;
using HuberNet = dlib::add_loss_layer<HuberMultioutputLoss, Body<dlib::input<dlib::matrix<float>>>>;

struct Samples {
  std::vector<dlib::matrix<float>> x;
  std::vector<dlib::matrix<float>> y;
};

Samples to_dlib(const std::vector<PoseSample>& samples, int side, const char* what) {
  Samples out;
  const int n = side * side;
  for (const PoseSample& s : samples) {
    if (s.features.type() != CV_32FC1 || s.features.rows != 1 || s.features.cols < n) {
      throw Error(std::string("pose network training: a ") + what + " sample has " +
                  std::to_string(s.features.cols) + " features, expected at least " +
                  std::to_string(n) + " (the window's pixels last)");
    }
    dlib::matrix<float> m(side, side);
    const float* f = s.features.ptr<float>(0) + (s.features.cols - n);
    for (int r = 0; r < side; ++r)
      for (int c = 0; c < side; ++c) m(r, c) = f[r * side + c];
    dlib::matrix<float> t(kOutputs, 1);
    for (int a = 0; a < 3; ++a) t(a) = static_cast<float>(s.angles_deg[a] / kScaleDeg);
    for (int a = 0; a < 2; ++a) {
      t(3 + a) = static_cast<float>(100.0 * s.window_offset_m[a] / kPoseNetOffsetScaleCm);
    }
    out.x.push_back(std::move(m));
    out.y.push_back(std::move(t));
  }
  return out;
}

// One dlib layer's parameters into a weight matrix (rows x cols, row-major in dlib's order)
// and a bias row that follows them.
void copy_params(const dlib::tensor& params, int rows, int cols, bool transpose, cv::Mat& w,
                 cv::Mat& b) {
  const float* p = params.host();
  const auto weights = static_cast<size_t>(rows) * static_cast<size_t>(cols);
  CV_Assert(params.size() == weights + static_cast<size_t>(transpose ? cols : rows));
  if (transpose) {
    // dlib's fc: inputs x outputs, then the outputs' biases.
    w.create(cols, rows, CV_32F);
    for (int i = 0; i < rows; ++i)
      for (int o = 0; o < cols; ++o) w.at<float>(o, i) = p[static_cast<size_t>(i * cols + o)];
    b.create(1, cols, CV_32F);
    for (int o = 0; o < cols; ++o) b.at<float>(o) = p[weights + static_cast<size_t>(o)];
  } else {
    // dlib's con: filters x (inputs * rows * columns), then the filters' biases.
    w.create(rows, cols, CV_32F);
    std::copy(p, p + weights, w.ptr<float>(0));
    b.create(1, rows, CV_32F);
    for (int o = 0; o < rows; ++o) b.at<float>(o) = p[weights + static_cast<size_t>(o)];
  }
}

template <typename Net>
PoseNet convert(Net& net, int side) {
  PoseNet out(side, {{16, 5}, {32, 3}, {64, 3}}, {128, kOutputs});
  auto& conv = out.conv();
  auto& dense = out.dense();
  // Layer indices from the top: 1 fc 3, 3 fc 128, 6 con 64, 9 con 32, 12 con 16.
  copy_params(dlib::layer<12>(net).layer_details().get_layer_params(), 16, 1 * 25, false,
              conv[0].weights, conv[0].bias);
  copy_params(dlib::layer<9>(net).layer_details().get_layer_params(), 32, 16 * 9, false,
              conv[1].weights, conv[1].bias);
  copy_params(dlib::layer<6>(net).layer_details().get_layer_params(), 64, 32 * 9, false,
              conv[2].weights, conv[2].bias);
  copy_params(dlib::layer<3>(net).layer_details().get_layer_params(), out.flat_inputs(), 128, true,
              dense[0].weights, dense[0].bias);
  copy_params(dlib::layer<1>(net).layer_details().get_layer_params(), 128, kOutputs, true,
              dense[1].weights, dense[1].bias);
  out.prepare();
  return out;
}

}  // namespace

void PoseNetTrainOptions::validate() const {
  require_option(epochs >= 1 && epochs <= 1000, "epochs", std::to_string(epochs), "1..1000");
  require_option(batch >= 1 && batch <= 4096, "batch", std::to_string(batch), "1..4096");
  require_option(rate > 0 && std::isfinite(rate), "rate", std::to_string(rate), "> 0");
  require_option(huber_delta_deg >= 0 && std::isfinite(huber_delta_deg), "huber_delta_deg",
                 std::to_string(huber_delta_deg), ">= 0 (0: mean squared error)");
  require_option(input_side == 32, "input_side", std::to_string(input_side),
                 "32 (the trained network's input)");
}

namespace {

template <typename Net>
PoseNet train_epochs(Net& net, const Samples& train, const Samples& val,
                     const std::vector<PoseSample>& validation, const PoseNetTrainOptions& options,
                     PoseNetTrainReport* report,
                     const std::function<void(const std::string&)>& progress) {
  const auto t0 = std::chrono::steady_clock::now();
  const int side = options.input_side;
  std::srand(options.seed);  // dlib draws its initial weights from std::rand()
  // (at the first step: the net's layers are set up then, not at construction)
  dlib::dnn_trainer<Net, dlib::adam> trainer(net, dlib::adam(0.0005, 0.9, 0.999));
  trainer.set_learning_rate(options.rate);
  trainer.set_min_learning_rate(options.rate / 100);
  trainer.set_mini_batch_size(static_cast<unsigned long>(options.batch));
  trainer.be_quiet();
  std::mt19937 rng(options.seed);
  std::vector<size_t> order(train.x.size());
  std::iota(order.begin(), order.end(), size_t{0});
  PoseNetTrainReport rep;
  PoseNet best;
  double best_key = 1e30;
  for (int epoch = 0; epoch < options.epochs; ++epoch) {
    std::shuffle(order.begin(), order.end(), rng);
    std::vector<dlib::matrix<float>> bx, by;
    for (size_t k = 0; k < order.size(); ++k) {
      bx.push_back(train.x[order[k]]);
      by.push_back(train.y[order[k]]);
      if (bx.size() == static_cast<size_t>(options.batch) || k + 1 == order.size()) {
        trainer.train_one_step(bx, by);
        bx.clear();
        by.clear();
      }
    }
    trainer.get_net();  // waits for the trainer's thread
    net.clean();
    if (epoch + 1 == (options.epochs + 1) / 2) trainer.set_learning_rate(options.rate / 10);
    const std::vector<dlib::matrix<float>> pred = net(val.x, 256);
    cv::Vec3d mae(0, 0, 0);
    for (size_t i = 0; i < pred.size(); ++i)
      for (int a = 0; a < 3; ++a)
        mae[a] +=
            std::abs(static_cast<double>(pred[i](a)) * kScaleDeg - validation[i].angles_deg[a]);
    mae /= static_cast<double>(pred.size());
    rep.validation_mae_deg.push_back(mae);
    double offset_mm = 0.0;
    for (size_t i = 0; i < pred.size(); ++i)
      for (int a = 0; a < 2; ++a)
        offset_mm += std::abs(static_cast<double>(pred[i](3 + a)) * kPoseNetOffsetScaleCm * 10.0 -
                              1000.0 * validation[i].window_offset_m[a]);
    offset_mm /= 2.0 * static_cast<double>(pred.size());
    rep.validation_offset_mm.push_back(offset_mm);
    std::ostringstream line;
    line.precision(3);
    line << "epoch " << epoch + 1 << "/" << options.epochs << ": validation yaw " << mae[0]
         << " pitch " << mae[1] << " roll " << mae[2] << " deg, window offset " << offset_mm
         << " mm ("
         << std::lround(
                std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count())
         << " s)";
    const double key = mae[0] + mae[1];
    if (key < best_key) {
      best_key = key;
      rep.best_epoch = epoch;
      best = convert(net, side);
      rep.validation_outputs.clear();
      for (const auto& p : pred) rep.validation_outputs.emplace_back(p(0), p(1), p(2), p(3), p(4));
      line << ", best so far";
    }
    if (progress) progress(line.str());
  }
  rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (report != nullptr) *report = rep;
  return best;
}

}  // namespace

PoseNet train_pose_net(const std::vector<PoseSample>& fit,
                       const std::vector<PoseSample>& validation,
                       const PoseNetTrainOptions& options, PoseNetTrainReport* report,
                       const std::function<void(const std::string&)>& progress) {
  options.validate();
  if (fit.empty() || validation.empty()) {
    throw Error("pose network training: " + std::to_string(fit.size()) + " training and " +
                std::to_string(validation.size()) + " validation samples, expected some of each");
  }
  const int side = options.input_side;
  const Samples train = to_dlib(fit, side, "training");
  const Samples val = to_dlib(validation, side, "validation");
  if (options.huber_delta_deg > 0) {
    HuberNet net;
    net.loss_details().delta = options.huber_delta_deg / kScaleDeg;
    return train_epochs(net, train, val, validation, options, report, progress);
  }
  SquaredNet net;
  return train_epochs(net, train, val, validation, options, report, progress);
}

}  // namespace headloc
