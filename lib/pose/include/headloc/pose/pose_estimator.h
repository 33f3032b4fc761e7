// Head pose (yaw, pitch, roll) from the head window's depth: depth-verified-tracking-head-pose.txt
// section III.B. Features (pose_features.h) -> standardised -> cv::PCA (the seed's "most important
// features") -> components scaled by one common factor (mean component variance 1; not whitened,
// which would give the noise components the weight of the main ones) -> three epsilon-support-
// vector regressors (cv::ml::SVM, EPS_SVR, RBF kernel), one per angle; or (PoseRegressor::
// kKernelRidge) one kernel ridge regression on a shared basis: m training samples as centres c_j,
// phi_j(z) = exp(-gamma |z - c_j|^2) and a constant, angle = w_a . phi(z), w_a by ridge least
// squares (||Phi w - y||^2 + lambda n ||w||^2) on every training sample; one kernel evaluation
// per centre serves all three angles, so the file and the time grow with m, not with the data.
//
// Angles (DESIGN.md), degrees: yaw is the signed horizontal angle from the head-to-camera
// direction to the face direction (0 = looking at the camera; + = turned towards the camera's +x,
// image right, for a person straight ahead); pitch + = looking up; roll + = tilted towards the
// person's right shoulder. As a rotation of the head relative to a frame whose forward axis points
// at the camera: R = Rz(yaw) Rx(pitch) Ry(roll) (x lateral, y forward, z up; yaw first).
// Trained range: yaw -90..90, pitch -45..45, roll -30..30.
//
// Confidence: per angle a predicted error scale sigma (degrees) from a log-linear model
//   ln sigma = c0 + c1 Z_ref + c2 (1 - measured_share) + c3 ln(1 + r / r_median) + 0.635
// (r: the PCA reconstruction error of the sample, r_median its median on the training set; the
// 0.635 is -E[ln |N(0,1)|], so that c is fitted by least squares on ln |error|), fitted on
// held-out training identities. confidence = P(|error| < 10 deg) = erf(10 / (sigma sqrt 2)).
// A far head (noisy disparity), a head with few measured pixels or one unlike the training faces
// gets a larger sigma and a lower confidence.
#pragma once

#include <array>
#include <filesystem>
#include <functional>
#include <iosfwd>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/ml.hpp>

#include "headloc/core/error.h"
#include "headloc/pose/pose_features.h"
#include "headloc/pose/pose_kernels.h"
#include "headloc/pose/pose_net.h"

namespace headloc {

// Version 2 adds `regressor` (svr or krr) and the kernel ridge fields, 3 the yaw experts, 4 the
// width of their blend (`yaw_blend_deg`; version 3 files blend over kYawBlendDeg), 5 the
// unfamiliar-window floor, 6 the network regressor (`regressor: cnn`, `network`,
// `unfamiliar_residual`), 7 more networks averaged with the first (`ensemble`: a list of maps like
// `network`; absent: one network); versions 1..6 are still read.
inline constexpr int kPoseModelVersion = 7;
inline constexpr const char* kPoseModelFormat = "headloc-pose-model";
inline constexpr double kPoseWithinDeg = 10.0;  // the seed's "correct" threshold
inline constexpr double kYawBlendDeg = 10.0;    // version 3's width of the experts' takeover

enum PoseAngle { kYaw = 0, kPitch = 1, kRoll = 2 };
const char* to_string(PoseAngle angle);

// One training or evaluation sample.
struct PoseSample {
  cv::Mat features;               // 1 x pose_feature_count CV_32F
  cv::Vec3d angles_deg{0, 0, 0};  // truth: yaw, pitch, roll
  double depth_m = 0.0;           // Z_ref
  double measured_share = 0.0;    // PoseFeatures::measured_share
  int identity = 0;               // which (mixed) person: for splits by identity
  // A jittered copy (PoseDataOptions::jitter_copies): trains the regressors only; the
  // standardisation, PCA and the residual's median are fitted on the other samples.
  bool jittered = false;
  // Where the feature window was centred relative to the true head centre, metres (left
  // rectified frame; rendered data only, 0 when unknown): the locator's error or a jitter.
  cv::Vec3d window_offset_m{0, 0, 0};
};

// Parameters of one regressor (cv::ml::SVM EPS_SVR, RBF kernel K = exp(-gamma |a - b|^2) on the
// scaled PCA components).
struct PoseSvrParams {
  double c = 10.0;           // SVM C; > 0 (kernel ridge: the ridge lambda)
  double gamma = 0.05;       // RBF gamma; > 0 (about 1 / components for the scaled inputs)
  double epsilon_deg = 1.0;  // insensitive tube, degrees; >= 0 (kernel ridge: unused)
};

// kCnn: a small network on the grey window's pixels (pose_net.h; PoseFeatureOptions::pixels),
// trained beforehand (pose_net_train.h) and handed to PoseModel::train in
// PoseTrainOptions::network; the standardisation and PCA are still fitted, for the confidence's
// residual term and the unfamiliar-window floor only.
enum class PoseRegressor { kSvr, kKernelRidge, kCnn };

struct PoseTrainOptions {
  PoseFeatureOptions features;
  PoseRegressor regressor = PoseRegressor::kSvr;
  int pca_components = 24;  // 2..feature count
  // The grid the training searches for each angle: every C times every gamma factor (gamma =
  // factor / components); the pair with the lowest mean absolute error on the calibration
  // samples (held-out training identities) wins.
  std::vector<double> c_grid{10.0, 100.0, 1000.0};
  std::vector<double> gamma_factors{0.25, 1.0};
  double epsilon_deg = 1.0;  // >= 0
  // Weight of the intensity block after standardisation, relative to the depth block (each
  // block is scaled to unit total variance first); >= 0.
  double intensity_weight = 1.0;
  double depth_weight = 1.0;  // the same for the depth block (0: intensity only); >= 0
  // The same for the mirror scores (PoseFeatureOptions::symmetry), a block of their own; >= 0.
  double symmetry_weight = 1.0;
  // Kernel ridge: the basis size m (training samples taken evenly in their order; all when
  // fewer), 1..20000, and the ridge values lambda searched per angle (> 0). gamma_factors is
  // searched too, one gamma for the three angles (the lowest sum of their calibration MAEs).
  int centres = 1000;
  std::vector<double> ridge_grid{1e-3, 1e-2, 1e-1};
  // Kernel ridge only: coarse-to-fine yaw. Two more weight vectors on the same basis (no extra
  // kernel evaluations), one per side, fitted to the training samples with yaw beyond
  // +-yaw_expert_split_deg; at prediction the side's expert takes over from the coarse yaw when
  // |coarse yaw| passes the takeover T (blended linearly over T -+ W / 2, the blend width W).
  // Their lambda (ridge_grid), T (yaw_takeover_grid, deg) and W (yaw_blend_grid, deg) are chosen
  // on the calibration samples; when none beats the coarse yaw there the model keeps the coarse
  // yaw only. A wide W is a soft blend: a coarse yaw near the takeover gets part of the expert.
  bool yaw_experts = false;
  double yaw_expert_split_deg = 30.0;                       // 0..80
  std::vector<double> yaw_takeover_grid{30.0, 40.0, 50.0};  // each in 5..85
  std::vector<double> yaw_blend_grid{kYawBlendDeg};         // each in 1..120
  // Instead of the takeover: a gate on the same basis (two more weight vectors, ridge fits to
  // the indicators yaw < -split and yaw > +split) gives each side expert its share of the yaw,
  // gn and gp (clamped to 0..1, at most 1 together), the coarse yaw the rest: a soft blend
  // that does not hinge on the coarse yaw passing a threshold. Its lambda and the experts' are
  // chosen from ridge_grid on the calibration samples; yaw_takeover_grid and yaw_blend_grid
  // are unused.
  bool yaw_gate = false;
  // Kernel ridge only: window alignment. Two more weight vectors on the same basis predict the
  // window's offset from the true head centre (x, y; PoseSample::window_offset_m, which the
  // jittered copies spread), lambda chosen from ridge_grid on the calibration samples. The
  // estimator then extracts the features a second time at the centre moved back by it and
  // predicts from those (PoseEstimator); the model keeps them only when they predict the
  // calibration offsets better than 0 (the given centre) does.
  bool window_alignment = false;
  // kCnn: the trained network (its input side the features' hog_size, 3 outputs: the angles / 30
  // deg, or 5: and the window's offset, pose_net.h); the model keeps a copy, and drops the
  // offset outputs when they do not predict the calibration offsets better than 0. Unused
  // otherwise.
  const PoseNet* network = nullptr;
  void validate() const;
};

struct PoseTrainReport {
  std::array<PoseSvrParams, 3> chosen;                 // per angle
  std::array<double, 3> calibration_mae_deg{0, 0, 0};  // of the chosen parameters
  int train_samples = 0, calibration_samples = 0;
  double explained_variance = 0.0;  // share of the standardised feature variance in the PCA
  // Yaw experts (PoseTrainOptions::yaw_experts): the calibration yaw MAE of the coarse yaw
  // alone (calibration_mae_deg[0] is the combined one), the chosen lambda and takeover (0: the
  // experts did not beat the coarse yaw and are not used).
  double coarse_yaw_mae_deg = 0.0, yaw_expert_lambda = 0.0, yaw_takeover_deg = 0.0;
  double yaw_blend_deg = 0.0;
  // Window alignment: the calibration samples' mean |offset| (x and y, mm) of the given centre
  // and left after the predicted offset is taken off; 0 without alignment.
  double offset_given_mm = 0.0, offset_aligned_mm = 0.0;
  double seconds = 0.0;
};

struct PoseEstimate {
  cv::Vec3d angles_deg{0, 0, 0};  // yaw, pitch, roll
  cv::Vec3d sigma_deg{0, 0, 0};   // predicted error scale per angle
  cv::Vec3d confidence{0, 0, 0};  // P(|error| < 10 deg) per angle, 0..1
  double min_confidence() const;
  double depth_m = 0.0;
  double measured_share = 0.0;
  // With window alignment (PoseModel::aligns): the window's predicted offset from the true head
  // centre (x, y, metres; with PoseEstimatorOptions::alignment_steps > 1 the total move so far,
  // each step's prediction added and the total clamped to max_alignment_m); the estimator moves
  // the window back by it. 0 otherwise.
  cv::Vec2d window_offset_m{0, 0};
  bool aligned = false;     // the estimate is from a moved window
  int alignment_looks = 0;  // looks at moved windows that gave the estimate (0: none)
  double ms = 0.0;          // features + prediction, wall time
};
std::ostream& operator<<(std::ostream& os, const PoseEstimate& e);

// The trained model: everything the estimator needs, as the model file stores it.
class PoseModel {
 public:
  PoseModel() = default;

  // train: the regressors' samples; calibration: held-out identities for the parameter search
  // and the confidence fit (the final regressors are trained on both). progress (optional) gets
  // a line per step. Throws Error on empty sets or features of the wrong length.
  static PoseModel train(const std::vector<PoseSample>& train,
                         const std::vector<PoseSample>& calibration,
                         const PoseTrainOptions& options, PoseTrainReport* report = nullptr,
                         const std::function<void(const std::string&)>& progress = {});

  // File: OpenCV FileStorage YAML, `format: headloc-pose-model`, `version: 3` (1 and 2 are
  // read too; 3 added the kernel ridge's yaw experts; docs/pose.md).
  // read() throws FileError naming the file for an unreadable file, another format or version,
  // or inconsistent sizes; write() throws FileError when it cannot write.
  static PoseModel read(const std::filesystem::path& path);
  void write(const std::filesystem::path& path) const;

  bool trained() const { return !pca_mean_.empty(); }
  const PoseFeatureOptions& feature_options() const { return features_; }
  int components() const { return eigenvectors_.rows; }
  PoseRegressor regressor() const { return regressor_; }
  // Support vectors (all three SVRs) or basis centres (kernel ridge): what the time grows with.
  int basis_size() const;
  // Coarse-to-fine yaw (kernel ridge): the takeover |yaw| in degrees, 0 when there are no experts.
  double yaw_takeover_deg() const { return yaw_takeover_deg_; }
  // The width of the experts' blend around the takeover, degrees (version 3 files: kYawBlendDeg).
  double yaw_blend_deg() const { return yaw_blend_deg_; }
  // Windows whose nearest_centre_kernel is under this get the largest sigma (0: no such floor).
  double unfamiliar_kernel() const { return unfamiliar_kernel_; }
  // kCnn: windows whose PCA residual is above this get the largest sigma (0: no such floor), and
  // so do windows without contrast (every standardised pixel 0: a flat image).
  double unfamiliar_residual() const { return unfamiliar_residual_; }
  // kCnn: the first network (the one trained with the model: the confidence and the window's
  // first move are its), and how many networks predict the angles (1 + ensemble).
  const PoseNet& network() const { return net_; }
  int networks() const { return 1 + static_cast<int>(ensemble_.size()); }
  // Network k of networks() (0: network()).
  const PoseNet& network_at(int k) const {
    return k == 0 ? net_ : ensemble_.at(static_cast<size_t>(k - 1));
  }
  // kCnn: one more network whose outputs predict() averages with the others' (an ensemble;
  // version 7 files). It must read the same window (input side) and give the same outputs as
  // the first (a network with the offsets added to a model that dropped them loses them too);
  // the confidence stays the first network's (fitted on its errors alone: with the
  // ensemble's smaller errors it is conservative). Throws Error otherwise.
  void add_network(PoseNet net);
  bool yaw_gated() const { return !krr_yaw_gate_.empty(); }
  // Window alignment (PoseTrainOptions::window_alignment): predict() fills window_offset_m.
  bool aligns() const {
    return !krr_offset_.empty() || (regressor_ == PoseRegressor::kCnn && net_.outputs() == 5);
  }
  // Whether the depth cells enter the prediction (a depth block weight above 0).
  bool uses_depth_cells() const;
  std::string regressor_summary() const;  // e.g. "krr gamma 0.0156, 1000 centres"
  std::string description;                // free text kept in the file (how it was trained)

  // Predicts from a feature row (1 x pose_feature_count CV_32F) with its depth and measured share.
  // Throws Error for a row of the wrong length. kernels: the kernel ridge's basis dot products
  // in one pass over the weights padded at load (pose_basis_dots) or column by column
  // (pose_basis_dots_reference): the same sums, the same answers to the bit.
  // mirror (network models only; others ignore it): the angles and offset are the mean of the
  // window's and its left-right mirror's (yaw, roll and the offset's x negated back): one more
  // forward pass. A model with several networks (add_network) averages all of them (each with
  // its mirror).
  PoseEstimate predict(const cv::Mat& features, double depth_m, double measured_share,
                       PoseKernels kernels = PoseKernels::kFast, bool mirror = false) const;
  // The estimator's first look: the window offset alone, without the PCA residual, the angles
  // and the confidence; 0 for a model that does not align. A network model asks its first
  // network only (one forward pass, whatever the ensemble).
  // kernels: as predict()'s (kReference: the offset predict() gives with them).
  cv::Vec2d predict_window_offset(const cv::Mat& features,
                                  PoseKernels kernels = PoseKernels::kFast) const;
  // The largest kernel value exp(-gamma |z - c_j|^2) over the kernel ridge's centres for a feature
  // row: near 1 for a window like a training sample, near 0 for one unlike all of them; 1 for a
  // model without centres (SVR).
  double nearest_centre_kernel(const cv::Mat& features) const;

 private:
  // Standardise, project, scale: 1 x k CV_32F; reconstruction (optional): the PCA residual.
  // kFast: the same float and double operations in loops (pose_project_row) instead of OpenCV's
  // matrix expressions and cv::gemm.
  cv::Mat project(const cv::Mat& features, double* reconstruction,
                  PoseKernels kernels = PoseKernels::kReference) const;
  void check_feature_row(const cv::Mat& features) const;
  // The run-time layouts (built by read() and train(), not stored): the transposed eigenvectors,
  // and the kernel ridge weights, experts, gate and offset side by side, padded to 8 columns.
  void build_run_time_layout();
  // Each row of raw projected (rows x k); reconstruction (optional): each row's PCA residual.
  cv::Mat project_rows(const cv::Mat& raw, std::vector<double>* reconstruction) const;
  // Training steps: the standardisation, block weights and PCA of the training features (k
  // components; returns the share of the variance kept), and one angle's confidence model from
  // its calibration errors.
  double fit_projection(const cv::Mat& x, const PoseTrainOptions& options, int k);
  void fit_confidence(int angle, const std::vector<PoseSample>& calibration,
                      const std::vector<double>& reconstruction,
                      const std::vector<double>& errors_deg);
  // The regressors' training (after the projection): SVR grid search per angle, or the kernel
  // ridge search; each fills report->chosen / calibration_mae_deg and the confidence.
  void train_svr_angles(const cv::Mat& z, const cv::Mat& zc, const std::vector<PoseSample>& train,
                        const std::vector<PoseSample>& calibration,
                        const std::vector<double>& recon_cal, const PoseTrainOptions& options,
                        PoseTrainReport& report,
                        const std::function<void(const std::string&)>& say);
  void train_kernel_ridge(const cv::Mat& z, const cv::Mat& zc, const std::vector<PoseSample>& train,
                          const std::vector<PoseSample>& calibration,
                          const std::vector<double>& recon_cal, const PoseTrainOptions& options,
                          PoseTrainReport& report,
                          const std::function<void(const std::string&)>& say);
  void train_network(const std::vector<PoseSample>& calibration,
                     const std::vector<double>& recon_cal, const PoseTrainOptions& options,
                     PoseTrainReport& report, const std::function<void(const std::string&)>& say);
  // The network's outputs from a feature row (its last input_side^2 values): angles /
  // target_scale_deg_, then the window offset (x, y, metres; 0 without it). all: the mean over
  // the first network and the ensemble's, else the first network's alone.
  std::array<double, 5> network_outputs(const cv::Mat& features, PoseKernels kernels,
                                        bool all = true) const;
  cv::Mat kernel_row(const cv::Mat& z) const;
  // Whether a network reads and answers as net_ (the ensemble's condition).
  bool fits_ensemble(const PoseNet& net) const {
    return net.input_side() == net_.input_side() && net.outputs() == net_.outputs();
  }
  // The regressor part of read(); bad makes the FileError naming the file.
  void read_svr(const cv::FileStorage& fs, int k,
                const std::function<FileError(const std::string&)>& bad);
  void read_kernel_ridge(const cv::FileStorage& fs, int k, int version,
                         const std::function<FileError(const std::string&)>& bad);
  void read_network(const cv::FileStorage& fs, int version,
                    const std::function<FileError(const std::string&)>& bad);

  PoseFeatureOptions features_;
  cv::Mat feature_mean_, feature_scale_;  // 1 x n CV_32F: standardisation (and block weights)
  cv::Mat pca_mean_, eigenvectors_;       // 1 x n, k x n CV_32F
  cv::Mat component_scale_;               // 1 x k CV_32F: 1 / sqrt(mean kept eigenvalue)
  double reconstruction_median_ = 1.0;    // of the training samples
  // The smallest nearest_centre_kernel of the calibration samples that are not centres (file
  // version 5; 0: none, as version 1-4 files): a window below it is unlike every calibration face,
  // and its angles get the largest sigma (confidence near 0).
  double unfamiliar_kernel_ = 0.0;
  // kCnn (file version 6): the largest PCA residual of the calibration samples.
  double unfamiliar_residual_ = 0.0;
  PoseNet net_;
  std::vector<PoseNet> ensemble_;   // kCnn, version 7: networks averaged with net_
  double target_scale_deg_ = 30.0;  // the regressors predict angle / this
  cv::Mat confidence_coeffs_;       // 3 x 4 CV_64F, rows yaw, pitch, roll
  PoseRegressor regressor_ = PoseRegressor::kSvr;
  std::array<cv::Ptr<cv::ml::SVM>, 3> svm_;
  double krr_gamma_ = 0.0;
  cv::Mat krr_centres_;  // m x k CV_32F
  cv::Mat krr_weights_;  // (m + 1) x 3 CV_64F: columns yaw, pitch, roll; last row the constant
  // Yaw experts on the same basis: (m + 1) x 2 CV_64F, columns negative and positive yaw side;
  // used when yaw_takeover_deg_ > 0.
  cv::Mat krr_yaw_experts_;
  // The gated yaw (PoseTrainOptions::yaw_gate): (m + 1) x 2 CV_64F, the gates of the negative and
  // positive side; empty: the takeover.
  cv::Mat krr_yaw_gate_;
  // Window alignment: (m + 1) x 2 CV_64F, the offset x and y in cm; empty: none.
  cv::Mat krr_offset_;
  double yaw_takeover_deg_ = 0.0;
  double yaw_blend_deg_ = kYawBlendDeg;
  // build_run_time_layout(): n x k' CV_32F (pose_transpose_eigenvectors); (m + 1) x 8 (or 16)
  // CV_64F, and where each matrix starts in it (-1: absent).
  cv::Mat eigenvectors_t_;
  cv::Mat krr_all_;
  int all_experts_ = -1, all_gate_ = -1, all_offset_ = -1;
};

struct PoseEstimatorOptions {
  // Below this measured share of the window's inner cells the estimator answers nothing (the
  // head is too poorly measured to say anything); 0..1.
  double min_measured_share = 0.25;
  // With a model that aligns (PoseModel::aligns): the second pass at the moved window (off: the
  // first window's estimate, as a model without alignment). The move is at most
  // max_alignment_m in x and y.
  bool align = true;
  double max_alignment_m = 0.05;  // 0..0.2
  // Iterated alignment (docs/pose.md, "Sixth pass"): each look at a moved window also predicts
  // that window's offset; with alignment_steps n the window is moved n times (n + 1 looks), the
  // total move at most max_alignment_m per axis. 1: one move, two looks (the fourth pass's
  // estimator, to the bit). 1..3.
  int alignment_steps = 1;
  // With alignment_steps > 1: no further move once the last predicted offset is under this in
  // both x and y (metres; 0: always alignment_steps moves). 0..0.05.
  double alignment_stop_m = 0.0;
  // With alignment_steps > 1: the angles are the mean of the moved windows' looks (false: the
  // last look's). The sigma and confidence are the last look's.
  bool average_aligned = false;
  // Network models: each look at the moved window gives the mean of the window's and its mirror
  // image's angles (PoseModel::predict's mirror; one more network pass a head). On by default
  // since 2026-12-25 (docs/pose.md, "Eleventh pass"); the first look, which only moves the
  // window, is never mirrored.
  bool mirror_average = true;
  // The fast kernels (pose_kernels.h) or the plain references they are tested against: the same
  // answers to the bit, the references slower (tests/pose/pose_kernels_test.cc).
  PoseKernels kernels = PoseKernels::kFast;
  void validate() const;
};

// The run-time estimator: a model and the camera. One per thread of callers.
class PoseEstimator {
 public:
  PoseEstimator(PoseModel model, const PoseCamera& camera,
                const PoseEstimatorOptions& options = {});

  // The pose of the head centred at center_left (left rectified frame, metres): nullopt when the
  // window has too little measured depth (an expected outcome). Images as extract_pose_features.
  std::optional<PoseEstimate> estimate(const cv::Mat& disparity, const cv::Mat& measured,
                                       const cv::Mat& left, const cv::Vec3d& center_left) const;

  const PoseModel& model() const { return model_; }

 private:
  PoseModel model_;
  PoseCamera camera_;
  PoseEstimatorOptions options_;
};

}  // namespace headloc
