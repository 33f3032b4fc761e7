#include "headloc/pose/pose_estimator.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <ostream>
#include <sstream>
#include <string>
#include <utility>

#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr double kLnAbsNormal = 0.635;  // -E[ln |N(0,1)|]
constexpr double kMinSigmaDeg = 0.5, kMaxSigmaDeg = 180.0;
constexpr double kMinFeatureSd = 1e-3;
constexpr int kConfidenceTerms = 4;
constexpr const char* kSvmNames[3] = {"svm_yaw", "svm_pitch", "svm_roll"};

std::string str(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

cv::Mat stack_features(const std::vector<PoseSample>& samples, int n, const char* what) {
  cv::Mat x(static_cast<int>(samples.size()), n, CV_32F);
  for (size_t i = 0; i < samples.size(); ++i) {
    const cv::Mat& f = samples[i].features;
    if (f.type() != CV_32FC1 || f.rows != 1 || f.cols != n) {
      throw Error(std::string("pose training: ") + what + " sample " + std::to_string(i) + " has " +
                  std::to_string(f.total()) + " features, expected " + std::to_string(n));
    }
    f.copyTo(x.row(static_cast<int>(i)));
  }
  return x;
}

cv::Ptr<cv::ml::SVM> train_svr(const cv::Mat& z, const cv::Mat& y, const PoseSvrParams& p,
                               double target_scale_deg) {
  cv::Ptr<cv::ml::SVM> svm = cv::ml::SVM::create();
  svm->setType(cv::ml::SVM::EPS_SVR);
  svm->setKernel(cv::ml::SVM::RBF);
  svm->setC(p.c);
  svm->setGamma(p.gamma);
  svm->setP(p.epsilon_deg / target_scale_deg);
  svm->setTermCriteria(
      cv::TermCriteria(cv::TermCriteria::MAX_ITER + cv::TermCriteria::EPS, 100000, 1e-4));
  svm->train(cv::ml::TrainData::create(z, cv::ml::ROW_SAMPLE, y));
  return svm;
}

std::array<double, kConfidenceTerms> confidence_terms(double depth_m, double measured_share,
                                                      double reconstruction, double median) {
  return {1.0, depth_m, 1.0 - measured_share, std::log1p(reconstruction / median)};
}

}  // namespace

const char* to_string(PoseAngle angle) {
  switch (angle) {
    case kYaw:
      return "yaw";
    case kPitch:
      return "pitch";
    case kRoll:
      return "roll";
  }
  return "?";
}

double PoseEstimate::min_confidence() const {
  return std::min({confidence[0], confidence[1], confidence[2]});
}

std::ostream& operator<<(std::ostream& os, const PoseEstimate& e) {
  return os << "yaw " << e.angles_deg[0] << " pitch " << e.angles_deg[1] << " roll "
            << e.angles_deg[2] << " deg (sigma " << e.sigma_deg[0] << ", " << e.sigma_deg[1] << ", "
            << e.sigma_deg[2] << "; confidence " << e.confidence[0] << ", " << e.confidence[1]
            << ", " << e.confidence[2] << ") at " << e.depth_m << " m";
}

void PoseTrainOptions::validate() const {
  features.validate();
  const int n = pose_feature_count(features);
  require_option(pca_components >= 2 && pca_components <= n, "pca_components",
                 std::to_string(pca_components), "2.." + std::to_string(n));
  require_option(!c_grid.empty(), "c_grid", "empty", "at least one C");
  for (double c : c_grid) require_option(c > 0, "c_grid", str(c), "> 0");
  require_option(!gamma_factors.empty(), "gamma_factors", "empty", "at least one factor");
  for (double g : gamma_factors) require_option(g > 0, "gamma_factors", str(g), "> 0");
  require_option(epsilon_deg >= 0, "epsilon_deg", str(epsilon_deg), ">= 0");
  require_option(intensity_weight >= 0, "intensity_weight", str(intensity_weight), ">= 0");
  require_option(depth_weight >= 0, "depth_weight", str(depth_weight), ">= 0");
  require_option(symmetry_weight >= 0, "symmetry_weight", str(symmetry_weight), ">= 0");
  require_option(centres >= 1 && centres <= 20000, "centres", std::to_string(centres), "1..20000");
  require_option(!ridge_grid.empty(), "ridge_grid", "empty", "at least one lambda");
  for (double r : ridge_grid) require_option(r > 0, "ridge_grid", str(r), "> 0");
  require_option(!yaw_experts || regressor == PoseRegressor::kKernelRidge, "yaw_experts", "on",
                 "with the kernel ridge regressor only");
  require_option(!window_alignment || regressor == PoseRegressor::kKernelRidge, "window_alignment",
                 "on", "with the kernel ridge regressor only");
  require_option(yaw_expert_split_deg >= 0 && yaw_expert_split_deg <= 80, "yaw_expert_split_deg",
                 str(yaw_expert_split_deg), "0..80");
  require_option(!yaw_takeover_grid.empty(), "yaw_takeover_grid", "empty", "at least one");
  for (double t : yaw_takeover_grid) {
    require_option(t >= 5 && t <= 85, "yaw_takeover_grid", str(t), "5..85");
  }
  require_option(!yaw_blend_grid.empty(), "yaw_blend_grid", "empty", "at least one");
  for (double w : yaw_blend_grid) {
    require_option(w >= 1 && w <= 120, "yaw_blend_grid", str(w), "1..120");
  }
  if (regressor == PoseRegressor::kCnn) {
    require_option(features.intensity && features.pixels, "features.pixels", "off",
                   "on (the network reads the grey window's pixels)");
    require_option(network != nullptr && !network->empty(), "network", "none",
                   "a trained network (train_pose_net)");
    require_option(
        network->input_side() == features.hog_size &&
            (network->outputs() == 3 || network->outputs() == 5),
        "network", network->summary(),
        "input side hog_size (" + std::to_string(features.hog_size) + "), 3 or 5 outputs");
  }
  require_option(depth_weight > 0 || (features.intensity && intensity_weight > 0),
                 "depth_weight, intensity_weight", str(depth_weight) + ", " + str(intensity_weight),
                 "not both zero");
}

void PoseEstimatorOptions::validate() const {
  require_option(min_measured_share >= 0 && min_measured_share <= 1, "min_measured_share",
                 str(min_measured_share), "0..1");
  require_option(max_alignment_m >= 0 && max_alignment_m <= 0.2, "max_alignment_m",
                 str(max_alignment_m), "0..0.2");
  require_option(alignment_steps >= 1 && alignment_steps <= 3, "alignment_steps",
                 std::to_string(alignment_steps), "1..3");
  require_option(alignment_stop_m >= 0 && alignment_stop_m <= 0.05, "alignment_stop_m",
                 str(alignment_stop_m), "0..0.05");
}

cv::Mat PoseModel::project(const cv::Mat& features, double* reconstruction,
                           PoseKernels kernels) const {
  if (kernels == PoseKernels::kFast && !eigenvectors_t_.empty()) {
    const int n = features.cols, k = eigenvectors_.rows;
    cv::Mat xs(1, n, CV_32F), coeffs(1, k, CV_32F);
    const float *f = features.ptr<float>(0), *mean = feature_mean_.ptr<float>(0);
    const float *scale = feature_scale_.ptr<float>(0), *pca_mean = pca_mean_.ptr<float>(0);
    auto* x = xs.ptr<float>(0);
    for (int j = 0; j < n; ++j) x[j] = (f[j] - mean[j]) * scale[j] - pca_mean[j];
    auto* c = coeffs.ptr<float>(0);
    pose_project_row(x, eigenvectors_t_, k, c);
    if (reconstruction != nullptr) {
      cv::Mat diff(1, n, CV_32F);
      pose_back_project_row(c, eigenvectors_, diff.ptr<float>(0));
      auto* d = diff.ptr<float>(0);
      for (int j = 0; j < n; ++j) d[j] = x[j] - d[j];
      *reconstruction = cv::norm(diff, cv::NORM_L2SQR) / std::max(1, n);
    }
    const float* cs = component_scale_.ptr<float>(0);
    for (int j = 0; j < k; ++j) c[j] *= cs[j];
    return coeffs;
  }
  cv::Mat xs = (features - feature_mean_).mul(feature_scale_) - pca_mean_;
  cv::Mat coeffs = xs * eigenvectors_.t();  // 1 x k
  if (reconstruction != nullptr) {
    const cv::Mat back = coeffs * eigenvectors_;
    *reconstruction = cv::norm(xs - back, cv::NORM_L2SQR) / std::max(1, xs.cols);
  }
  return coeffs.mul(component_scale_);
}

namespace {

// A network's last layer cut to the three angles (the offset outputs dropped); prepare() again
// before running it.
void drop_offset_outputs(PoseNet& net) {
  PoseNetDense& last = net.dense().back();
  last.weights = last.weights.rowRange(0, 3).clone();
  last.bias = last.bias.colRange(0, 3).clone();
}

// One angle's regression target, angle / scale_deg, as a column.
cv::Mat angle_targets(const std::vector<PoseSample>& samples, int a, double scale_deg) {
  cv::Mat y(static_cast<int>(samples.size()), 1, CV_32F);
  for (int i = 0; i < y.rows; ++i) {
    y.at<float>(i) = static_cast<float>(samples[static_cast<size_t>(i)].angles_deg[a] / scale_deg);
  }
  return y;
}

struct SvrChoice {
  PoseSvrParams params;
  double mae_deg = std::numeric_limits<double>::infinity();
  std::vector<double> errors_deg;  // per calibration sample, at params
};

// The grid search over C and gamma for one angle: trained on (z, y), scored by the mean absolute
// error on the calibration samples (zc, yc).
SvrChoice grid_search_svr(const cv::Mat& z, const cv::Mat& y, const cv::Mat& zc, const cv::Mat& yc,
                          const PoseTrainOptions& options, double scale_deg, PoseAngle angle,
                          const std::function<void(const std::string&)>& say,
                          std::chrono::steady_clock::time_point t0) {
  SvrChoice best;
  for (double c : options.c_grid) {
    for (double gf : options.gamma_factors) {
      const PoseSvrParams p{c, gf / z.cols, options.epsilon_deg};
      const cv::Ptr<cv::ml::SVM> svm = train_svr(z, y, p, scale_deg);
      std::vector<double> err(static_cast<size_t>(zc.rows));
      double mae = 0.0;
      for (int i = 0; i < zc.rows; ++i) {
        const double e = static_cast<double>(svm->predict(zc.row(i)) - yc.at<float>(i)) * scale_deg;
        err[static_cast<size_t>(i)] = e;
        mae += std::abs(e);
      }
      mae /= zc.rows;
      say(std::string(to_string(angle)) + ": C " + str(c) + " gamma " + str(p.gamma) +
          ": calibration MAE " + str(mae) + " deg (" + str(seconds_since(t0)) + " s)");
      if (mae < best.mae_deg) best = {p, mae, std::move(err)};
    }
  }
  return best;
}

}  // namespace

double PoseModel::fit_projection(const cv::Mat& x, const PoseTrainOptions& options, int k) {
  const int n = x.cols;
  const int nd = pose_depth_feature_count(options.features);
  // Standardise each feature, then weight the blocks so that each has unit total variance.
  cv::Mat mean, sd;
  feature_mean_.create(1, n, CV_32F);
  feature_scale_.create(1, n, CV_32F);
  const int ns = pose_symmetry_feature_count(options.features);
  for (int j = 0; j < n; ++j) {
    cv::meanStdDev(x.col(j), mean, sd);
    const bool depth = j < nd, symmetry = j >= n - ns;
    const double block = depth ? nd : symmetry ? ns : n - nd - ns;
    const double weight = depth      ? options.depth_weight
                          : symmetry ? options.symmetry_weight
                                     : options.intensity_weight;
    feature_mean_.at<float>(j) = static_cast<float>(mean.at<double>(0));
    feature_scale_.at<float>(j) =
        static_cast<float>(weight / (std::max(sd.at<double>(0), kMinFeatureSd) * std::sqrt(block)));
  }
  cv::Mat xs(x.size(), CV_32F);
  for (int i = 0; i < x.rows; ++i) xs.row(i) = (x.row(i) - feature_mean_).mul(feature_scale_);
  const cv::PCA pca(xs, cv::noArray(), cv::PCA::DATA_AS_ROW, k);
  pca_mean_ = pca.mean.clone();
  eigenvectors_ = pca.eigenvectors.clone();
  // One scale for all components (their mean variance to 1), not whitening: whitening would
  // blow the low-variance (noise) components up to the weight of the main ones in the RBF
  // distance.
  component_scale_.create(1, k, CV_32F);
  double kept = 0.0;
  for (int j = 0; j < k; ++j)
    kept += std::max(static_cast<double>(pca.eigenvalues.at<float>(j)), 0.0);
  component_scale_.setTo(1.0 / std::sqrt(std::max(kept / k, 1e-12)));
  cv::Mat col_mean, col_sd;
  double total = 0.0;
  for (int j = 0; j < n; ++j) {
    cv::meanStdDev(xs.col(j), col_mean, col_sd);
    total += col_sd.at<double>(0) * col_sd.at<double>(0);
  }
  return total > 0 ? kept / total : 0.0;
}

cv::Mat PoseModel::project_rows(const cv::Mat& raw, std::vector<double>* reconstruction) const {
  cv::Mat z(raw.rows, eigenvectors_.rows, CV_32F);
  if (reconstruction != nullptr) reconstruction->resize(static_cast<size_t>(raw.rows));
  for (int i = 0; i < raw.rows; ++i) {
    project(raw.row(i),
            reconstruction != nullptr ? &(*reconstruction)[static_cast<size_t>(i)] : nullptr)
        .copyTo(z.row(i));
  }
  return z;
}

void PoseModel::fit_confidence(int a, const std::vector<PoseSample>& calibration,
                               const std::vector<double>& reconstruction,
                               const std::vector<double>& errors_deg) {
  // Least squares of ln |error| on the terms, over the calibration samples.
  const int rows = static_cast<int>(calibration.size());
  cv::Mat design(rows, kConfidenceTerms, CV_64F), target(rows, 1, CV_64F);
  for (int i = 0; i < rows; ++i) {
    const PoseSample& s = calibration[static_cast<size_t>(i)];
    const auto t = confidence_terms(s.depth_m, s.measured_share,
                                    reconstruction[static_cast<size_t>(i)], reconstruction_median_);
    for (int j = 0; j < kConfidenceTerms; ++j) design.at<double>(i, j) = t[static_cast<size_t>(j)];
    target.at<double>(i) = std::log(std::max(std::abs(errors_deg[static_cast<size_t>(i)]), 0.05));
  }
  cv::Mat coeffs;
  cv::solve(design, target, coeffs, cv::DECOMP_SVD);
  confidence_coeffs_.row(a) = coeffs.t();
}

void PoseModel::train_svr_angles(const cv::Mat& z, const cv::Mat& zc,
                                 const std::vector<PoseSample>& train,
                                 const std::vector<PoseSample>& calibration,
                                 const std::vector<double>& recon_cal,
                                 const PoseTrainOptions& options, PoseTrainReport& report,
                                 const std::function<void(const std::string&)>& say) {
  const auto t0 = std::chrono::steady_clock::now();
  cv::Mat z_all, y_all;
  cv::vconcat(z, zc, z_all);
  for (int a = 0; a < 3; ++a) {
    const auto angle = static_cast<PoseAngle>(a);
    const cv::Mat y = angle_targets(train, a, target_scale_deg_);
    const cv::Mat yc = angle_targets(calibration, a, target_scale_deg_);
    const SvrChoice best =
        grid_search_svr(z, y, zc, yc, options, target_scale_deg_, angle, say, t0);
    report.chosen[static_cast<size_t>(a)] = best.params;
    report.calibration_mae_deg[static_cast<size_t>(a)] = best.mae_deg;
    fit_confidence(a, calibration, recon_cal, best.errors_deg);

    // The final regressor: the chosen parameters on training and calibration samples.
    cv::vconcat(y, yc, y_all);
    svm_[static_cast<size_t>(a)] = train_svr(z_all, y_all, best.params, target_scale_deg_);
    say(std::string(to_string(angle)) + ": chosen C " + str(best.params.c) + " gamma " +
        str(best.params.gamma) + ", " +
        std::to_string(svm_[static_cast<size_t>(a)]->getSupportVectors().rows) +
        " support vectors");
  }
}

namespace {

// m rows of z taken evenly in their order (all of them when fewer).
cv::Mat pick_centres(const cv::Mat& z, int m) {
  const int n = std::min(m, z.rows);
  cv::Mat c(n, z.cols, CV_32F);
  for (int i = 0; i < n; ++i) {
    z.row(static_cast<int>(static_cast<std::int64_t>(i) * z.rows / n)).copyTo(c.row(i));
  }
  return c;
}

// Phi: each row of z against the centres, exp(-gamma |z - c|^2), and a constant 1: rows x (m + 1).
cv::Mat kernel_matrix(const cv::Mat& z, const cv::Mat& centres, double gamma) {
  cv::Mat zz, cc, cross;
  cv::reduce(z.mul(z), zz, 1, cv::REDUCE_SUM, CV_64F);                 // rows x 1
  cv::reduce(centres.mul(centres), cc, 1, cv::REDUCE_SUM, CV_64F);     // m x 1
  cv::gemm(z, centres, 1.0, cv::noArray(), 0.0, cross, cv::GEMM_2_T);  // rows x m, float
  cv::Mat phi(z.rows, centres.rows + 1, CV_64F);
  for (int i = 0; i < z.rows; ++i) {
    const float* x = cross.ptr<float>(i);
    auto* out = phi.ptr<double>(i);
    for (int j = 0; j < centres.rows; ++j) {
      const double d2 = zz.at<double>(i) + cc.at<double>(j) - 2.0 * static_cast<double>(x[j]);
      out[j] = std::exp(-gamma * std::max(d2, 0.0));
    }
    out[centres.rows] = 1.0;
  }
  return phi;
}

// The smallest largest-kernel-value of the rows from `first` on (the calibration samples of
// [training; calibration]) against the m centres that pick_centres took from all the rows, leaving
// out the rows that are centres themselves (their own kernel is 1).
double calibration_kernel_floor(const cv::Mat& phi, int first, int m) {
  std::vector<bool> centre(static_cast<size_t>(phi.rows), false);
  const int n = std::min(m, phi.rows);
  for (int i = 0; i < n; ++i) {
    centre[static_cast<size_t>(static_cast<std::int64_t>(i) * phi.rows / n)] = true;
  }
  double floor = 1.0;
  for (int r = first; r < phi.rows; ++r) {
    if (centre[static_cast<size_t>(r)]) continue;
    const double* v = phi.ptr<double>(r);
    floor = std::min(floor, *std::max_element(v, v + m));
  }
  return floor < 1.0 ? floor : 0.0;
}

// Ridge weights for one target column: (Phi' Phi + lambda n I') w = Phi' y, the constant
// (last) not penalised.
cv::Mat ridge_solve(const cv::Mat& gram, const cv::Mat& phi_y, double lambda, int n) {
  cv::Mat a = gram.clone();
  for (int j = 0; j + 1 < a.rows; ++j) a.at<double>(j, j) += lambda * n;
  cv::Mat w;
  if (!cv::solve(a, phi_y, w, cv::DECOMP_CHOLESKY)) cv::solve(a, phi_y, w, cv::DECOMP_SVD);
  return w;
}

cv::Mat all_targets(const std::vector<PoseSample>& samples, double scale_deg) {
  cv::Mat y(static_cast<int>(samples.size()), 3, CV_64F);
  for (int i = 0; i < y.rows; ++i) {
    for (int a = 0; a < 3; ++a) {
      y.at<double>(i, a) = samples[static_cast<size_t>(i)].angles_deg[a] / scale_deg;
    }
  }
  return y;
}

struct RidgeChoice {
  double gamma = 0.0, total_mae = std::numeric_limits<double>::infinity();
  std::array<double, 3> lambda{0, 0, 0}, mae{0, 0, 0};
  std::array<std::vector<double>, 3> errors_deg;
};

// For one gamma: the best lambda per angle on the calibration samples.
// gram_out (if given) receives Phi' Phi.
RidgeChoice ridge_for_gamma(const cv::Mat& phi, const cv::Mat& y, const cv::Mat& phi_c,
                            const cv::Mat& yc, const std::vector<double>& ridge_grid,
                            double scale_deg, cv::Mat* gram_out = nullptr) {
  cv::Mat gram, phi_y;
  cv::mulTransposed(phi, gram, true);
  if (gram_out != nullptr) *gram_out = gram;
  cv::gemm(phi, y, 1.0, cv::noArray(), 0.0, phi_y, cv::GEMM_1_T);
  RidgeChoice best;
  best.total_mae = 0.0;
  for (int a = 0; a < 3; ++a) {
    double best_mae = std::numeric_limits<double>::infinity();
    for (double lambda : ridge_grid) {
      const cv::Mat pred = phi_c * ridge_solve(gram, phi_y.col(a), lambda, phi.rows);
      std::vector<double> err(static_cast<size_t>(yc.rows));
      double mae = 0.0;
      for (int i = 0; i < yc.rows; ++i) {
        err[static_cast<size_t>(i)] = (pred.at<double>(i) - yc.at<double>(i, a)) * scale_deg;
        mae += std::abs(err[static_cast<size_t>(i)]);
      }
      mae /= std::max(1, yc.rows);
      if (mae < best_mae) {
        best_mae = mae;
        best.lambda[static_cast<size_t>(a)] = lambda;
        best.errors_deg[static_cast<size_t>(a)] = std::move(err);
      }
    }
    best.mae[static_cast<size_t>(a)] = best_mae;
    best.total_mae += best_mae;
  }
  return best;
}

// The window offsets' regression targets: x and y of PoseSample::window_offset_m in cm.
cv::Mat offset_targets(const std::vector<PoseSample>& samples) {
  cv::Mat o(static_cast<int>(samples.size()), 2, CV_64F);
  for (int i = 0; i < o.rows; ++i) {
    o.at<double>(i, 0) = 100.0 * samples[static_cast<size_t>(i)].window_offset_m[0];
    o.at<double>(i, 1) = 100.0 * samples[static_cast<size_t>(i)].window_offset_m[1];
  }
  return o;
}

// The experts' share of the yaw at a coarse |yaw| (deg): 0 below T - W / 2, 1 above T + W / 2.
double expert_share(double abs_coarse_deg, double takeover_deg, double blend_deg) {
  return std::clamp((abs_coarse_deg - (takeover_deg - blend_deg / 2)) / blend_deg, 0.0, 1.0);
}

// Coarse yaw c and the side experts' yaws (negative side, positive side), all in the same unit:
// the coarse-to-fine yaw.
double combined_yaw(double coarse, double negative, double positive, double takeover, double blend,
                    double scale_deg) {
  const double w = expert_share(std::abs(coarse) * scale_deg, takeover, blend);
  return (1 - w) * coarse + w * (coarse >= 0 ? positive : negative);
}

// The gated yaw (PoseTrainOptions::yaw_gate): gate outputs gn, gp (the ridge's estimates of
// P(yaw below -split) and P(yaw above +split)) clamped to 0..1 and scaled down to sum at most 1;
// the coarse yaw keeps the rest.
double gated_yaw(double coarse, double negative, double positive, double gn, double gp) {
  gn = std::clamp(gn, 0.0, 1.0);
  gp = std::clamp(gp, 0.0, 1.0);
  const double sum = gn + gp;
  if (sum > 1) {
    gn /= sum;
    gp /= sum;
  }
  return (1 - gn - gp) * coarse + gn * negative + gp * positive;
}

// The gate's targets: per sample [yaw < -split, yaw > +split] as 0 or 1 (target units).
cv::Mat gate_targets(const cv::Mat& y, double split) {
  cv::Mat g(y.rows, 2, CV_64F);
  for (int i = 0; i < y.rows; ++i) {
    g.at<double>(i, 0) = y.at<double>(i, 0) < -split ? 1.0 : 0.0;
    g.at<double>(i, 1) = y.at<double>(i, 0) > split ? 1.0 : 0.0;
  }
  return g;
}

// Ridge weights of one side's expert: the rows of phi whose yaw target lies beyond the split on
// that side (sign -1 or +1); empty when fewer than 10 rows do.
cv::Mat side_expert(const cv::Mat& phi, const cv::Mat& y, int sign, double split, double lambda) {
  std::vector<int> rows;
  for (int i = 0; i < y.rows; ++i) {
    if (sign * y.at<double>(i, 0) > split) rows.push_back(i);
  }
  if (rows.size() < 10) return {};
  cv::Mat ps(static_cast<int>(rows.size()), phi.cols, CV_64F), ys(ps.rows, 1, CV_64F);
  for (size_t r = 0; r < rows.size(); ++r) {
    phi.row(rows[r]).copyTo(ps.row(static_cast<int>(r)));
    ys.at<double>(static_cast<int>(r)) = y.at<double>(rows[r], 0);
  }
  cv::Mat gram, phi_y;
  cv::mulTransposed(ps, gram, true);
  cv::gemm(ps, ys, 1.0, cv::noArray(), 0.0, phi_y, cv::GEMM_1_T);
  return ridge_solve(gram, phi_y, lambda, ps.rows);
}

struct ExpertChoice {
  double lambda = 0.0, takeover = 0.0, blend = kYawBlendDeg;
  double gate_lambda = 0.0;  // > 0: the gated yaw (takeover and blend unused)
  double mae = std::numeric_limits<double>::infinity();
  std::vector<double> errors_deg;
};

// The experts' lambda and takeover with the lowest calibration yaw MAE (coarse: the coarse yaw
// of the calibration samples, target units).
ExpertChoice choose_yaw_experts(const cv::Mat& phi, const cv::Mat& y, const cv::Mat& phi_c,
                                const cv::Mat& yc, const cv::Mat& coarse, const PoseTrainOptions& o,
                                double scale_deg) {
  ExpertChoice best;
  const double split = o.yaw_expert_split_deg / scale_deg;
  for (double lambda : o.ridge_grid) {
    const cv::Mat wn = side_expert(phi, y, -1, split, lambda);
    const cv::Mat wp = side_expert(phi, y, +1, split, lambda);
    if (wn.empty() || wp.empty()) return best;
    const cv::Mat pn = phi_c * wn, pp = phi_c * wp;
    for (double t : o.yaw_takeover_grid) {
      for (double w : o.yaw_blend_grid) {
        std::vector<double> err(static_cast<size_t>(yc.rows));
        double mae = 0.0;
        for (int i = 0; i < yc.rows; ++i) {
          const double yaw = combined_yaw(coarse.at<double>(i), pn.at<double>(i), pp.at<double>(i),
                                          t, w, scale_deg);
          err[static_cast<size_t>(i)] = (yaw - yc.at<double>(i, 0)) * scale_deg;
          mae += std::abs(err[static_cast<size_t>(i)]);
        }
        mae /= std::max(1, yc.rows);
        if (mae < best.mae) best = {lambda, t, w, 0.0, mae, std::move(err)};
      }
    }
  }
  return best;
}

// The gated yaw's expert and gate lambdas with the lowest calibration yaw MAE.
ExpertChoice choose_yaw_gate(const cv::Mat& phi, const cv::Mat& gram, const cv::Mat& y,
                             const cv::Mat& phi_c, const cv::Mat& yc, const cv::Mat& coarse,
                             const PoseTrainOptions& o, double scale_deg) {
  ExpertChoice best;
  const double split = o.yaw_expert_split_deg / scale_deg;
  cv::Mat phi_g;
  cv::gemm(phi, gate_targets(y, split), 1.0, cv::noArray(), 0.0, phi_g, cv::GEMM_1_T);
  std::vector<cv::Mat> gates;
  for (double gl : o.ridge_grid) gates.push_back(phi_c * ridge_solve(gram, phi_g, gl, phi.rows));
  for (double lambda : o.ridge_grid) {
    const cv::Mat wn = side_expert(phi, y, -1, split, lambda);
    const cv::Mat wp = side_expert(phi, y, +1, split, lambda);
    if (wn.empty() || wp.empty()) return best;
    const cv::Mat pn = phi_c * wn, pp = phi_c * wp;
    for (size_t g = 0; g < gates.size(); ++g) {
      std::vector<double> err(static_cast<size_t>(yc.rows));
      double mae = 0.0;
      for (int i = 0; i < yc.rows; ++i) {
        const double yaw = gated_yaw(coarse.at<double>(i), pn.at<double>(i), pp.at<double>(i),
                                     gates[g].at<double>(i, 0), gates[g].at<double>(i, 1));
        err[static_cast<size_t>(i)] = (yaw - yc.at<double>(i, 0)) * scale_deg;
        mae += std::abs(err[static_cast<size_t>(i)]);
      }
      mae /= std::max(1, yc.rows);
      if (mae < best.mae) {
        best = {lambda, o.yaw_expert_split_deg, kYawBlendDeg, o.ridge_grid[g], mae, std::move(err)};
      }
    }
  }
  return best;
}

// The window offset's ridge on the calibration samples: the lambda of `grid` whose predicted
// offsets leave the smallest mean |offset| (0: none beats the offsets as given), both means in mm.
struct OffsetChoice {
  double lambda = 0.0, given_mm = 0.0, aligned_mm = 0.0;
};
OffsetChoice choose_window_offset(const cv::Mat& phi, const cv::Mat& gram, const cv::Mat& phi_c,
                                  const std::vector<PoseSample>& train,
                                  const std::vector<PoseSample>& calibration,
                                  const std::vector<double>& grid) {
  cv::Mat phi_o;
  cv::gemm(phi, offset_targets(train), 1.0, cv::noArray(), 0.0, phi_o, cv::GEMM_1_T);
  const cv::Mat oc = offset_targets(calibration);
  const auto mean_mm = [&oc](const cv::Mat* pred) {  // cm -> mm
    double sum = 0.0;
    for (int i = 0; i < oc.rows; ++i) {
      const double dx = oc.at<double>(i, 0) - (pred ? pred->at<double>(i, 0) : 0.0);
      const double dy = oc.at<double>(i, 1) - (pred ? pred->at<double>(i, 1) : 0.0);
      sum += std::hypot(dx, dy);
    }
    return sum * 10.0 / std::max(1, oc.rows);
  };
  OffsetChoice best;
  best.given_mm = best.aligned_mm = mean_mm(nullptr);
  for (double lambda : grid) {
    const cv::Mat pred = phi_c * ridge_solve(gram, phi_o, lambda, phi.rows);
    const double left = mean_mm(&pred);
    if (left < best.aligned_mm) {
      best.aligned_mm = left;
      best.lambda = lambda;
    }
  }
  return best;
}

// The gamma search of the kernel ridge on the training centres: the best gamma and its lambdas
// by the sum of the angles' calibration MAEs; with the experts or the alignment, also that gamma's
// basis of the training and calibration samples and its Gram matrix, kept from the search (the
// same matrices as computing them again).
struct GammaSearch {
  RidgeChoice best;
  cv::Mat phi, phi_c, gram;
};

GammaSearch search_gamma(const cv::Mat& z, const cv::Mat& zc, const cv::Mat& y, const cv::Mat& yc,
                         const PoseTrainOptions& options, double scale_deg,
                         const std::function<void(const std::string&)>& say) {
  const cv::Mat centres = pick_centres(z, options.centres);
  GammaSearch r;
  RidgeChoice& best = r.best;
  const bool keep_basis = options.yaw_experts || options.window_alignment;
  for (double gf : options.gamma_factors) {
    const double gamma = gf / z.cols;
    cv::Mat phi_g = kernel_matrix(z, centres, gamma), phi_cg = kernel_matrix(zc, centres, gamma);
    cv::Mat gram_g;
    RidgeChoice c = ridge_for_gamma(phi_g, y, phi_cg, yc, options.ridge_grid, scale_deg,
                                    keep_basis ? &gram_g : nullptr);
    c.gamma = gamma;
    say("kernel ridge gamma " + str(gamma) + ": calibration MAE " + str(c.mae[0]) + " / " +
        str(c.mae[1]) + " / " + str(c.mae[2]) + " deg");
    if (c.total_mae < best.total_mae) {
      best = std::move(c);
      if (keep_basis) {
        r.phi = phi_g;
        r.phi_c = phi_cg;
        r.gram = gram_g;
      }
    }
  }
  if (keep_basis && r.phi.empty()) {  // no gamma scored (non-finite errors): as before the cache
    r.phi = kernel_matrix(z, centres, best.gamma);
    r.phi_c = kernel_matrix(zc, centres, best.gamma);
    cv::mulTransposed(r.phi, r.gram, true);
  }
  return r;
}

}  // namespace

void PoseModel::train_kernel_ridge(const cv::Mat& z, const cv::Mat& zc,
                                   const std::vector<PoseSample>& train,
                                   const std::vector<PoseSample>& calibration,
                                   const std::vector<double>& recon_cal,
                                   const PoseTrainOptions& options, PoseTrainReport& report,
                                   const std::function<void(const std::string&)>& say) {
  const cv::Mat y = all_targets(train, target_scale_deg_);
  const cv::Mat yc = all_targets(calibration, target_scale_deg_);
  GammaSearch search = search_gamma(z, zc, y, yc, options, target_scale_deg_, say);
  RidgeChoice& best = search.best;
  cv::Mat& phi = search.phi;
  const cv::Mat& phi_c = search.phi_c;
  cv::Mat& gram = search.gram;
  ExpertChoice experts;
  report.coarse_yaw_mae_deg = best.mae[0];
  if (options.yaw_experts) {
    cv::Mat phi_y;
    cv::gemm(phi, y.col(0), 1.0, cv::noArray(), 0.0, phi_y, cv::GEMM_1_T);
    const cv::Mat coarse = phi_c * ridge_solve(gram, phi_y, best.lambda[0], phi.rows);
    experts = options.yaw_gate
                  ? choose_yaw_gate(phi, gram, y, phi_c, yc, coarse, options, target_scale_deg_)
                  : choose_yaw_experts(phi, y, phi_c, yc, coarse, options, target_scale_deg_);
    if (experts.mae < best.mae[0]) {
      say("yaw experts: lambda " + str(experts.lambda) + " takeover " + str(experts.takeover) +
          " deg, blend " + str(experts.blend) + " deg, gate lambda " + str(experts.gate_lambda) +
          ", calibration yaw MAE " + str(best.mae[0]) + " -> " + str(experts.mae) + " deg");
      best.mae[0] = experts.mae;
      best.errors_deg[0] = experts.errors_deg;
    } else {
      say("yaw experts: no gain on the calibration samples (best " + str(experts.mae) +
          " deg against " + str(best.mae[0]) + "), coarse yaw only");
      experts = {};
    }
  }
  // Window alignment: the offset's lambda on the calibration samples.
  double offset_lambda = 0.0;
  if (options.window_alignment) {
    const OffsetChoice o =
        choose_window_offset(phi, gram, phi_c, train, calibration, options.ridge_grid);
    offset_lambda = o.lambda;
    report.offset_given_mm = o.given_mm;
    report.offset_aligned_mm = o.aligned_mm;
    say("window alignment: calibration |offset| " + str(o.given_mm) + " mm given, " +
        str(o.aligned_mm) + " mm aligned" +
        (offset_lambda > 0 ? " (lambda " + str(offset_lambda) + ")" : ": not used"));
  }
  // The final weights: the chosen gamma and lambdas on training and calibration samples, the
  // centres taken from both.
  cv::Mat z_all, y_all;
  cv::vconcat(z, zc, z_all);
  cv::vconcat(y, yc, y_all);
  krr_gamma_ = best.gamma;
  krr_centres_ = pick_centres(z_all, options.centres);
  phi = kernel_matrix(z_all, krr_centres_, krr_gamma_);
  unfamiliar_kernel_ = calibration_kernel_floor(phi, z.rows, krr_centres_.rows);
  say("unfamiliar window: nearest centre's kernel under " + str(unfamiliar_kernel_) +
      " (the least of the calibration samples)");
  cv::Mat phi_y;
  cv::mulTransposed(phi, gram, true);
  cv::gemm(phi, y_all, 1.0, cv::noArray(), 0.0, phi_y, cv::GEMM_1_T);
  krr_weights_.create(phi.cols, 3, CV_64F);
  for (int a = 0; a < 3; ++a) {
    const size_t i = static_cast<size_t>(a);
    ridge_solve(gram, phi_y.col(a), best.lambda[i], phi.rows).copyTo(krr_weights_.col(a));
    report.chosen[i] = {best.lambda[i], best.gamma, 0.0};
    report.calibration_mae_deg[i] = best.mae[i];
    fit_confidence(a, calibration, recon_cal, best.errors_deg[i]);
    say(std::string(to_string(static_cast<PoseAngle>(a))) + ": chosen lambda " +
        str(best.lambda[i]) + " gamma " + str(best.gamma) + ", " +
        std::to_string(krr_centres_.rows) + " centres");
  }
  krr_offset_.release();
  if (offset_lambda > 0) {
    std::vector<PoseSample> all = train;
    all.insert(all.end(), calibration.begin(), calibration.end());
    cv::Mat phi_o;
    cv::gemm(phi, offset_targets(all), 1.0, cv::noArray(), 0.0, phi_o, cv::GEMM_1_T);
    krr_offset_ = ridge_solve(gram, phi_o, offset_lambda, phi.rows);
  }
  yaw_takeover_deg_ = 0.0;
  krr_yaw_experts_.release();
  krr_yaw_gate_.release();
  if (experts.gate_lambda > 0) {
    cv::Mat phi_g;
    cv::gemm(phi, gate_targets(y_all, options.yaw_expert_split_deg / target_scale_deg_), 1.0,
             cv::noArray(), 0.0, phi_g, cv::GEMM_1_T);
    krr_yaw_gate_ = ridge_solve(gram, phi_g, experts.gate_lambda, phi.rows);
  }
  if (experts.takeover > 0) {
    const double split = options.yaw_expert_split_deg / target_scale_deg_;
    const cv::Mat wn = side_expert(phi, y_all, -1, split, experts.lambda);
    const cv::Mat wp = side_expert(phi, y_all, +1, split, experts.lambda);
    if (!wn.empty() && !wp.empty()) {
      cv::hconcat(wn, wp, krr_yaw_experts_);
      yaw_takeover_deg_ = experts.takeover;
      yaw_blend_deg_ = experts.blend;
    }
  }
  report.yaw_expert_lambda = experts.lambda;
  report.yaw_takeover_deg = yaw_takeover_deg_;
  report.yaw_blend_deg = yaw_takeover_deg_ > 0 ? yaw_blend_deg_ : 0.0;
}

cv::Mat PoseModel::kernel_row(const cv::Mat& z) const {
  const int m = krr_centres_.rows;
  cv::Mat phi(1, m + 1, CV_64F);
  auto* out = phi.ptr<double>(0);
  pose_rbf_row(z.ptr<float>(0), krr_centres_, krr_gamma_, out);
  out[m] = 1.0;
  return phi;
}

double PoseModel::nearest_centre_kernel(const cv::Mat& features) const {
  check_feature_row(features);
  if (regressor_ != PoseRegressor::kKernelRidge || krr_centres_.empty()) return 1.0;
  const cv::Mat phi = kernel_row(project(features, nullptr, PoseKernels::kFast));
  const auto* v = phi.ptr<double>(0);
  return *std::max_element(v, v + krr_centres_.rows);
}

bool PoseModel::uses_depth_cells() const {
  const int nd = pose_depth_feature_count(features_);
  for (int j = 0; j < nd && j < feature_scale_.cols; ++j) {
    if (feature_scale_.at<float>(j) != 0.f) return true;
  }
  return false;
}

void PoseModel::train_network(const std::vector<PoseSample>& calibration,
                              const std::vector<double>& recon_cal, const PoseTrainOptions& options,
                              PoseTrainReport& report,
                              const std::function<void(const std::string&)>& say) {
  net_ = *options.network;
  net_.prepare();
  // The residual floor: no calibration window lies above it.
  unfamiliar_residual_ = *std::max_element(recon_cal.begin(), recon_cal.end());
  say("network " + net_.summary() + "; unfamiliar window: PCA residual above " +
      str(unfamiliar_residual_));
  std::array<std::vector<double>, 3> errors;
  double given_mm = 0.0, aligned_mm = 0.0;
  for (const PoseSample& s : calibration) {
    const std::array<double, 5> v = network_outputs(s.features, PoseKernels::kFast);
    for (size_t a = 0; a < 3; ++a) {
      errors[a].push_back(v[a] * target_scale_deg_ - s.angles_deg[static_cast<int>(a)]);
    }
    for (int a = 0; a < 2; ++a) {
      given_mm += 1000.0 * std::abs(s.window_offset_m[a]);
      aligned_mm += 1000.0 * std::abs(s.window_offset_m[a] - v[3 + static_cast<size_t>(a)]);
    }
  }
  const auto n_cal = static_cast<double>(2 * calibration.size());
  if (net_.outputs() == 5) {
    report.offset_given_mm = given_mm / n_cal;
    report.offset_aligned_mm = aligned_mm / n_cal;
    say("window offset on the calibration persons: " + str(report.offset_given_mm) +
        " mm at the given centre, " + str(report.offset_aligned_mm) + " mm aligned");
    if (!(aligned_mm < given_mm)) {
      // Not better than the given centre: the offset outputs are dropped.
      drop_offset_outputs(net_);
      net_.prepare();
      report.offset_given_mm = report.offset_aligned_mm = 0.0;
    }
  }
  for (int a = 0; a < 3; ++a) {
    const auto ai = static_cast<size_t>(a);
    double mae = 0.0;
    for (double e : errors[ai]) mae += std::abs(e);
    report.calibration_mae_deg[ai] = mae / static_cast<double>(errors[ai].size());
    report.chosen[ai] = {};
    fit_confidence(a, calibration, recon_cal, errors[ai]);
  }
}

std::array<double, 5> PoseModel::network_outputs(const cv::Mat& features, PoseKernels kernels,
                                                 bool all) const {
  const int n = net_.input_side() * net_.input_side();
  CV_Assert(features.type() == CV_32FC1 && features.cols >= n && net_.outputs() <= 5);
  const float* in = features.ptr<float>(0) + (features.cols - n);
  std::array<double, 5> sum{};
  const auto run = [&](const PoseNet& net) {
    std::array<float, 5> out{};
    if (kernels == PoseKernels::kReference) {
      net.forward_reference(in, out.data());
    } else {
      net.forward(in, out.data());
    }
    for (size_t i = 0; i < out.size(); ++i) sum[i] += static_cast<double>(out[i]);
  };
  run(net_);
  int count = 1;
  if (all) {
    for (const PoseNet& net : ensemble_) run(net);
    count += static_cast<int>(ensemble_.size());
  }
  const double m = kPoseNetOffsetScaleCm / 100.0, w = 1.0 / count;
  return {sum[0] * w, sum[1] * w, sum[2] * w, sum[3] * w * m, sum[4] * w * m};
}

void PoseModel::add_network(PoseNet net) {
  if (regressor_ != PoseRegressor::kCnn) {
    throw Error("pose model: only a network model takes more networks");
  }
  if (net.input_side() == net_.input_side() && net.outputs() == 5 && net_.outputs() == 3) {
    // The model dropped its offsets (they did not beat the given centre): so does the ensemble.
    drop_offset_outputs(net);
  }
  if (!fits_ensemble(net)) {
    throw Error("pose model: the added network " + net.summary() +
                " does not read and answer as the model's " + net_.summary() +
                " (the same input side, and its outputs or more, are needed)");
  }
  net.prepare();
  ensemble_.push_back(std::move(net));
}

int PoseModel::basis_size() const {
  if (regressor_ == PoseRegressor::kKernelRidge) return krr_centres_.rows;
  if (regressor_ == PoseRegressor::kCnn) return 0;
  int n = 0;
  for (const auto& svm : svm_) n += svm.empty() ? 0 : svm->getSupportVectors().rows;
  return n;
}

std::string PoseModel::regressor_summary() const {
  std::ostringstream s;
  if (regressor_ == PoseRegressor::kKernelRidge) {
    s << "krr gamma " << krr_gamma_ << ", " << krr_centres_.rows << " centres";
    if (!krr_offset_.empty()) s << ", window alignment";
    if (yaw_takeover_deg_ > 0) {
      if (krr_yaw_gate_.empty()) {
        s << ", yaw experts beyond " << yaw_takeover_deg_ << " deg (blend " << yaw_blend_deg_
          << ")";
      } else {
        s << ", gated yaw experts beyond " << yaw_takeover_deg_ << " deg";
      }
    }
  } else if (regressor_ == PoseRegressor::kCnn) {
    s << "cnn " << net_.summary() << ", " << net_.multiply_adds() << " multiply-adds";
    if (!ensemble_.empty()) s << ", the mean of " << networks() << " networks";
  } else {
    s << "svr, " << basis_size() << " support vectors";
  }
  return s.str();
}

PoseModel PoseModel::train(const std::vector<PoseSample>& train,
                           const std::vector<PoseSample>& calibration,
                           const PoseTrainOptions& options, PoseTrainReport* report,
                           const std::function<void(const std::string&)>& progress) {
  options.validate();
  const auto t0 = std::chrono::steady_clock::now();
  const auto say = [&](const std::string& s) {
    if (progress) progress(s);
  };
  if (train.size() < 10) {
    throw Error("pose training: " + std::to_string(train.size()) +
                " training samples, expected at least 10");
  }
  if (calibration.size() < 5) {
    throw Error("pose training: " + std::to_string(calibration.size()) +
                " calibration samples, expected at least 5");
  }
  const int n = pose_feature_count(options.features);
  const auto plain_count = static_cast<int>(
      std::count_if(train.begin(), train.end(), [](const PoseSample& s) { return !s.jittered; }));
  const int k = std::min(options.pca_components, std::max(plain_count, 2) - 1);
  PoseModel m;
  m.features_ = options.features;
  const cv::Mat x = stack_features(train, n, "training");
  const cv::Mat xc = stack_features(calibration, n, "calibration");
  say("PCA of " + std::to_string(x.rows) + " x " + std::to_string(n) + " features to " +
      std::to_string(k) + " components");
  PoseTrainReport rep;
  rep.train_samples = x.rows;
  rep.calibration_samples = xc.rows;
  // The projection and the residual's median from the samples as the locator gives them; the
  // jittered copies (if any) train the regressors only.
  std::vector<int> plain_rows;
  for (size_t i = 0; i < train.size(); ++i) {
    if (!train[i].jittered) plain_rows.push_back(static_cast<int>(i));
  }
  if (plain_rows.size() < 10) {
    throw Error("pose training: " + std::to_string(plain_rows.size()) +
                " training samples that are not jittered copies, expected at least 10");
  }
  cv::Mat plain;
  if (plain_rows.size() == train.size()) {
    plain = x;
  } else {
    plain.create(static_cast<int>(plain_rows.size()), n, CV_32F);
    for (size_t r = 0; r < plain_rows.size(); ++r) {
      x.row(plain_rows[r]).copyTo(plain.row(static_cast<int>(r)));
    }
  }
  rep.explained_variance = m.fit_projection(plain, options, k);

  std::vector<double> recon_all, recon_train, recon_cal;
  const cv::Mat z = m.project_rows(x, &recon_all);
  const cv::Mat zc = m.project_rows(xc, &recon_cal);
  for (int r : plain_rows) recon_train.push_back(recon_all[static_cast<size_t>(r)]);
  std::nth_element(recon_train.begin(),
                   recon_train.begin() + static_cast<std::ptrdiff_t>(recon_train.size() / 2),
                   recon_train.end());
  m.reconstruction_median_ = std::max(recon_train[recon_train.size() / 2], 1e-9);

  m.confidence_coeffs_ = cv::Mat::zeros(3, kConfidenceTerms, CV_64F);
  for (int a = 0; a < 3; ++a) {
    const cv::Mat y = angle_targets(train, a, m.target_scale_deg_);
    cv::Mat y_mean, y_sd;
    cv::meanStdDev(y, y_mean, y_sd);
    if (!(y_sd.at<double>(0) > 1e-6)) {
      throw Error(std::string("pose training: every training sample has the same ") +
                  to_string(static_cast<PoseAngle>(a)) + " (nothing to learn)");
    }
  }
  m.regressor_ = options.regressor;
  if (options.regressor == PoseRegressor::kSvr) {
    m.train_svr_angles(z, zc, train, calibration, recon_cal, options, rep, say);
  } else if (options.regressor == PoseRegressor::kCnn) {
    m.train_network(calibration, recon_cal, options, rep, say);
  } else {
    m.train_kernel_ridge(z, zc, train, calibration, recon_cal, options, rep, say);
  }
  m.build_run_time_layout();
  rep.seconds = seconds_since(t0);
  if (report != nullptr) *report = rep;
  return m;
}

void PoseModel::check_feature_row(const cv::Mat& features) const {
  CV_Assert(trained());
  const int n = feature_mean_.cols;
  if (features.type() != CV_32FC1 || features.rows != 1 || features.cols != n) {
    throw Error("pose model: " + std::to_string(features.total()) + " features, expected " +
                std::to_string(n));
  }
}

void PoseModel::build_run_time_layout() {
  eigenvectors_t_ = pose_transpose_eigenvectors(eigenvectors_);
  krr_all_.release();
  all_experts_ = all_gate_ = all_offset_ = -1;
  if (regressor_ != PoseRegressor::kKernelRidge || krr_weights_.empty()) return;
  std::vector<cv::Mat> parts{krr_weights_};
  int col = krr_weights_.cols;
  const auto add = [&](const cv::Mat& w, int& at) {
    if (w.empty()) return;
    at = col;
    col += w.cols;
    parts.push_back(w);
  };
  if (yaw_takeover_deg_ > 0) add(krr_yaw_experts_, all_experts_);
  add(krr_yaw_gate_, all_gate_);
  add(krr_offset_, all_offset_);
  cv::Mat all;
  cv::hconcat(parts, all);
  krr_all_ = pose_pad_basis_weights(all);
}

cv::Vec2d PoseModel::predict_window_offset(const cv::Mat& features, PoseKernels kernels) const {
  check_feature_row(features);
  if (regressor_ == PoseRegressor::kCnn) {
    if (net_.outputs() != 5) return {0, 0};
    const std::array<double, 5> v = network_outputs(features, kernels, false);
    return {v[3], v[4]};
  }
  if (kernels == PoseKernels::kReference || krr_offset_.empty() || krr_all_.empty()) {
    return predict(features, 0.0, 0.0, PoseKernels::kReference).window_offset_m;
  }
  const cv::Mat phi = kernel_row(project(features, nullptr, PoseKernels::kFast));
  std::array<double, 16> all{};
  CV_Assert(krr_all_.cols <= static_cast<int>(all.size()));
  pose_basis_dots(phi.ptr<double>(0), krr_all_, all.data());
  const auto at = static_cast<size_t>(all_offset_);
  return {all[at] / 100.0, all[at + 1] / 100.0};
}

PoseEstimate PoseModel::predict(const cv::Mat& features, double depth_m, double measured_share,
                                PoseKernels kernels, bool mirror) const {
  check_feature_row(features);
  double recon = 0.0;
  const cv::Mat z = project(features, &recon, kernels);
  PoseEstimate e;
  e.depth_m = depth_m;
  e.measured_share = measured_share;
  const auto t = confidence_terms(depth_m, measured_share, recon, reconstruction_median_);
  cv::Mat phi;
  // Kernel ridge: every weight column's dot product with phi, one pass per matrix (each column
  // summed in the order of j, as krr_dot does).
  std::array<double, 3> angle{};
  std::array<double, 2> expert{}, gate{}, offset{};
  if (regressor_ == PoseRegressor::kKernelRidge) {
    phi = kernel_row(z);
    const double* p = phi.ptr<double>(0);
    if (kernels == PoseKernels::kReference || krr_all_.empty()) {
      pose_basis_dots_reference(p, krr_weights_, angle.data());
      if (yaw_takeover_deg_ > 0) pose_basis_dots_reference(p, krr_yaw_experts_, expert.data());
      if (!krr_yaw_gate_.empty()) pose_basis_dots_reference(p, krr_yaw_gate_, gate.data());
      if (!krr_offset_.empty()) pose_basis_dots_reference(p, krr_offset_, offset.data());
    } else {
      std::array<double, 16> all{};
      CV_Assert(krr_all_.cols <= static_cast<int>(all.size()));
      pose_basis_dots(p, krr_all_, all.data());
      const auto take = [&](int at, double* out, int cols) {
        for (int c = 0; c < cols; ++c)
          out[c] = all[static_cast<size_t>(at) + static_cast<size_t>(c)];
      };
      take(0, angle.data(), 3);
      if (all_experts_ >= 0) take(all_experts_, expert.data(), 2);
      if (all_gate_ >= 0) take(all_gate_, gate.data(), 2);
      if (all_offset_ >= 0) take(all_offset_, offset.data(), 2);
    }
  }
  // A window farther from every centre than any calibration face: the model does not know it.
  bool unfamiliar = false;
  if (unfamiliar_kernel_ > 0 && !phi.empty()) {
    const double* p = phi.ptr<double>(0);
    unfamiliar = *std::max_element(p, p + krr_centres_.rows) < unfamiliar_kernel_;
  }
  if (regressor_ == PoseRegressor::kCnn) {
    // The window's pixels (the last input_side^2 features; the depth cells before them).
    const int side = net_.input_side(), n = features.cols;
    const cv::Mat px(side, side, CV_32F,
                     const_cast<float*>(features.ptr<float>(0)) + (n - side * side));
    std::array<double, 5> v = network_outputs(features, kernels);
    if (mirror) {
      // The window's mirror image: its pixels flipped left-right.
      cv::Mat flipped = features.clone();
      cv::Mat flipped_px(side, side, CV_32F, flipped.ptr<float>(0) + (n - side * side));
      cv::flip(px, flipped_px, 1);
      const std::array<double, 5> w = network_outputs(flipped, kernels);
      v = {(v[0] - w[0]) / 2, (v[1] + w[1]) / 2, (v[2] - w[2]) / 2, (v[3] - w[3]) / 2,
           (v[4] + w[4]) / 2};
    }
    angle = {v[0], v[1], v[2]};
    if (net_.outputs() == 5) e.window_offset_m = {v[3], v[4]};
    // A window without contrast (a flat image: pose_features writes its standardised pixels
    // as 0) shows no face, whatever its PCA residual: unfamiliar too.
    unfamiliar =
        (unfamiliar_residual_ > 0 && recon > unfamiliar_residual_) || cv::countNonZero(px) == 0;
  }
  for (int a = 0; a < 3; ++a) {
    double v = regressor_ != PoseRegressor::kSvr
                   ? angle[static_cast<size_t>(a)]
                   : static_cast<double>(svm_[static_cast<size_t>(a)]->predict(z));
    if (a == 0 && !krr_yaw_gate_.empty()) {
      v = gated_yaw(v, expert[0], expert[1], gate[0], gate[1]);
    } else if (a == 0 && yaw_takeover_deg_ > 0 &&
               expert_share(std::abs(v) * target_scale_deg_, yaw_takeover_deg_, yaw_blend_deg_) >
                   0) {
      v = combined_yaw(v, expert[0], expert[1], yaw_takeover_deg_, yaw_blend_deg_,
                       target_scale_deg_);
    }
    e.angles_deg[a] = v * target_scale_deg_;
    if (a == 0 && !krr_offset_.empty()) e.window_offset_m = {offset[0] / 100.0, offset[1] / 100.0};
    double ln_sigma = kLnAbsNormal;
    for (int j = 0; j < kConfidenceTerms; ++j) {
      ln_sigma += confidence_coeffs_.at<double>(a, j) * t[static_cast<size_t>(j)];
    }
    const double sigma =
        unfamiliar ? kMaxSigmaDeg : std::clamp(std::exp(ln_sigma), kMinSigmaDeg, kMaxSigmaDeg);
    e.sigma_deg[a] = sigma;
    e.confidence[a] = std::erf(kPoseWithinDeg / (sigma * std::sqrt(2.0)));
  }
  return e;
}

void PoseModel::write(const std::filesystem::path& path) const {
  CV_Assert(trained());
  try {
    // A network model's matrices (about 230 000 floats) in base64 (a quarter of the text's size;
    // cv::FileStorage reads either); the other models' as text, as before.
    const int base64 = regressor_ == PoseRegressor::kCnn ? cv::FileStorage::BASE64 : 0;
    cv::FileStorage fs(path.string(),
                       cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML | base64);
    if (!fs.isOpened()) throw FileError(path, "cannot be opened for writing");
    fs << "format" << kPoseModelFormat << "version" << kPoseModelVersion;
    fs << "description" << description;
    fs << "features"
       << "{";
    fs << "grid" << features_.grid << "border" << features_.border << "window_m"
       << features_.window_m << "depth_range_m" << features_.depth_range_m << "intensity"
       << static_cast<int>(features_.intensity) << "hog_size" << features_.hog_size << "hog_mask"
       << static_cast<int>(features_.hog_mask) << "hog_cells" << features_.hog_cells << "symmetry"
       << static_cast<int>(features_.symmetry);  // version 4
    if (features_.pixels) fs << "pixels" << 1;   // optional: absent, the HOG
    fs << "}";
    fs << "feature_mean" << feature_mean_ << "feature_scale" << feature_scale_;
    fs << "pca_mean" << pca_mean_ << "eigenvectors" << eigenvectors_;
    fs << "component_scale" << component_scale_;
    fs << "reconstruction_median" << reconstruction_median_;
    fs << "target_scale_deg" << target_scale_deg_;
    fs << "confidence_coeffs" << confidence_coeffs_;
    fs << "unfamiliar_kernel" << unfamiliar_kernel_;  // version 5
    if (regressor_ == PoseRegressor::kKernelRidge) {
      fs << "regressor"
         << "krr";
      fs << "krr_gamma" << krr_gamma_ << "krr_centres" << krr_centres_ << "krr_weights"
         << krr_weights_;
      // Version 3: the coarse-to-fine yaw (0 and no matrix: none).
      fs << "yaw_takeover_deg" << yaw_takeover_deg_;
      if (yaw_takeover_deg_ > 0) fs << "krr_yaw_experts" << krr_yaw_experts_;
      // Version 4: the width of their blend.
      if (yaw_takeover_deg_ > 0) fs << "yaw_blend_deg" << yaw_blend_deg_;
      // Version 4: the gated yaw (absent: the takeover).
      if (yaw_takeover_deg_ > 0 && !krr_yaw_gate_.empty()) fs << "krr_yaw_gate" << krr_yaw_gate_;
      // Version 4: the window alignment (absent: none).
      if (!krr_offset_.empty()) fs << "krr_window_offset" << krr_offset_;
    } else if (regressor_ == PoseRegressor::kCnn) {
      fs << "regressor"
         << "cnn";
      fs << "unfamiliar_residual" << unfamiliar_residual_;
      fs << "network"
         << "{";
      net_.write(fs);
      fs << "}";
      // Version 7: the ensemble (absent: one network).
      if (!ensemble_.empty()) {
        fs << "ensemble"
           << "[";
        for (const PoseNet& net : ensemble_) {
          fs << "{";
          net.write(fs);
          fs << "}";
        }
        fs << "]";
      }
    } else {
      fs << "regressor"
         << "svr";
      for (size_t a = 0; a < 3; ++a) {
        fs << kSvmNames[a] << "{";
        svm_[a]->write(fs);
        fs << "}";
      }
    }
    fs.release();
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("cannot be written: ") + e.what());
  }
}

void PoseModel::read_svr(const cv::FileStorage& fs, int k,
                         const std::function<FileError(const std::string&)>& bad) {
  regressor_ = PoseRegressor::kSvr;
  for (size_t a = 0; a < 3; ++a) {
    const cv::FileNode node = fs[kSvmNames[a]];
    if (!node.isMap()) throw bad(std::string("has no '") + kSvmNames[a] + "' map");
    cv::Ptr<cv::ml::SVM> svm = cv::ml::SVM::create();
    svm->read(node);
    if (!svm->isTrained() || svm->getType() != cv::ml::SVM::EPS_SVR || svm->getVarCount() != k) {
      throw bad(std::string("'") + kSvmNames[a] + "' is not a trained EPS_SVR regressor of " +
                std::to_string(k) + " inputs");
    }
    svm_[a] = svm;
  }
}

void PoseModel::read_kernel_ridge(const cv::FileStorage& fs, int k, int version,
                                  const std::function<FileError(const std::string&)>& bad) {
  regressor_ = PoseRegressor::kKernelRidge;
  // Version 3's yaw experts (absent before: none).
  yaw_takeover_deg_ = 0.0;
  if (!fs["yaw_takeover_deg"].empty()) fs["yaw_takeover_deg"] >> yaw_takeover_deg_;
  if (!(yaw_takeover_deg_ == 0 || (yaw_takeover_deg_ >= 5 && yaw_takeover_deg_ <= 85))) {
    throw bad("'yaw_takeover_deg' must be 0 (no yaw experts) or 5..85");
  }
  if (yaw_takeover_deg_ > 0) fs["krr_yaw_experts"] >> krr_yaw_experts_;
  // Version 4's blend width (version 3: kYawBlendDeg).
  yaw_blend_deg_ = kYawBlendDeg;
  if (yaw_takeover_deg_ > 0 && version >= 4) {
    if (fs["yaw_blend_deg"].empty()) throw bad("'yaw_blend_deg' is missing (version 4)");
    fs["yaw_blend_deg"] >> yaw_blend_deg_;
    if (!(yaw_blend_deg_ >= 1 && yaw_blend_deg_ <= 120)) {
      throw bad("'yaw_blend_deg' must be 1..120");
    }
  }
  krr_offset_.release();
  if (version >= 4 && !fs["krr_window_offset"].empty()) fs["krr_window_offset"] >> krr_offset_;
  krr_yaw_gate_.release();
  if (yaw_takeover_deg_ > 0 && version >= 4 && !fs["krr_yaw_gate"].empty()) {
    fs["krr_yaw_gate"] >> krr_yaw_gate_;
  }
  fs["krr_gamma"] >> krr_gamma_;
  fs["krr_centres"] >> krr_centres_;
  fs["krr_weights"] >> krr_weights_;
  if (!(krr_gamma_ > 0) || !std::isfinite(krr_gamma_)) throw bad("'krr_gamma' must be > 0");
  if (krr_centres_.type() != CV_32FC1 || krr_centres_.cols != k || krr_centres_.rows < 1) {
    throw bad("'krr_centres' must be an m x " + std::to_string(k) + " float matrix");
  }
  if (krr_weights_.type() != CV_64FC1 || krr_weights_.rows != krr_centres_.rows + 1 ||
      krr_weights_.cols != 3) {
    throw bad("'krr_weights' must be a " + std::to_string(krr_centres_.rows + 1) +
              " x 3 double matrix");
  }
  if (yaw_takeover_deg_ > 0 &&
      (krr_yaw_experts_.type() != CV_64FC1 || krr_yaw_experts_.rows != krr_centres_.rows + 1 ||
       krr_yaw_experts_.cols != 2)) {
    throw bad("'krr_yaw_experts' must be a " + std::to_string(krr_centres_.rows + 1) +
              " x 2 double matrix");
  }
  if (!krr_offset_.empty() &&
      (krr_offset_.type() != CV_64FC1 || krr_offset_.rows != krr_centres_.rows + 1 ||
       krr_offset_.cols != 2 || !cv::checkRange(krr_offset_))) {
    throw bad("'krr_window_offset' must be a finite " + std::to_string(krr_centres_.rows + 1) +
              " x 2 double matrix");
  }
  if (!krr_yaw_gate_.empty() &&
      (krr_yaw_gate_.type() != CV_64FC1 || krr_yaw_gate_.rows != krr_centres_.rows + 1 ||
       krr_yaw_gate_.cols != 2 || !cv::checkRange(krr_yaw_gate_))) {
    throw bad("'krr_yaw_gate' must be a finite " + std::to_string(krr_centres_.rows + 1) +
              " x 2 double matrix");
  }
  if (!cv::checkRange(krr_centres_) || !cv::checkRange(krr_weights_) ||
      (yaw_takeover_deg_ > 0 && !cv::checkRange(krr_yaw_experts_))) {
    throw bad("holds a non-finite number");
  }
}

void PoseModel::read_network(const cv::FileStorage& fs, int version,
                             const std::function<FileError(const std::string&)>& bad) {
  regressor_ = PoseRegressor::kCnn;
  if (!features_.pixels) throw bad("regressor 'cnn' needs 'features.pixels: 1'");
  if (fs["unfamiliar_residual"].empty()) throw bad("has no 'unfamiliar_residual'");
  fs["unfamiliar_residual"] >> unfamiliar_residual_;
  if (!(unfamiliar_residual_ >= 0) || !std::isfinite(unfamiliar_residual_)) {
    throw bad("'unfamiliar_residual' must be a number >= 0");
  }
  net_ = PoseNet::read(fs["network"],
                       [&](const std::string& what) { return bad("network: " + what); });
  if (net_.input_side() != features_.hog_size || (net_.outputs() != 3 && net_.outputs() != 5)) {
    throw bad("network " + net_.summary() + ": expected input side " +
              std::to_string(features_.hog_size) + " and 3 or 5 outputs");
  }
  const cv::FileNode ensemble = fs["ensemble"];
  if (ensemble.empty()) return;
  if (version < 7) throw bad("'ensemble' needs version 7");
  if (!ensemble.isSeq() || ensemble.size() == 0) {
    throw bad("'ensemble' must be a list of networks");
  }
  for (size_t i = 0; i < ensemble.size(); ++i) {
    const std::string which = "ensemble network " + std::to_string(i + 1);
    PoseNet net = PoseNet::read(ensemble[static_cast<int>(i)], [&](const std::string& what) {
      std::string message = which;
      message += ": ";
      message += what;
      return bad(message);
    });
    if (!fits_ensemble(net)) {
      std::string what = which;
      what += " " + net.summary() + ": expected the first network's input side and outputs (";
      what += net_.summary() + ")";
      throw bad(what);
    }
    ensemble_.push_back(std::move(net));
  }
}

PoseModel PoseModel::read(const std::filesystem::path& path) {
  PoseModel m;
  const auto bad = [&](const std::string& what) { return FileError(path, what); };
  try {
    cv::FileStorage fs(path.string(), cv::FileStorage::READ);
    if (!fs.isOpened()) throw bad("cannot be opened as a pose model (OpenCV YAML)");
    std::string format;
    fs["format"] >> format;
    if (format != kPoseModelFormat) {
      throw bad("format '" + format + "': expected '" + kPoseModelFormat + "'");
    }
    int version = 0;
    fs["version"] >> version;
    if (version < 1 || version > kPoseModelVersion) {
      throw bad("version " + std::to_string(version) + ": expected 1.." +
                std::to_string(kPoseModelVersion));
    }
    fs["description"] >> m.description;
    const cv::FileNode f = fs["features"];
    if (!f.isMap()) throw bad("has no 'features' map");
    int intensity = 0;
    f["grid"] >> m.features_.grid;
    f["border"] >> m.features_.border;
    f["window_m"] >> m.features_.window_m;
    f["depth_range_m"] >> m.features_.depth_range_m;
    f["intensity"] >> intensity;
    f["hog_size"] >> m.features_.hog_size;
    int hog_mask = 0;  // absent in the first models: off
    if (!f["hog_mask"].empty()) f["hog_mask"] >> hog_mask;
    m.features_.intensity = intensity != 0;
    m.features_.hog_mask = hog_mask != 0;
    if (!f["hog_cells"].empty()) f["hog_cells"] >> m.features_.hog_cells;  // absent: 4
    int symmetry = 0;  // version 4; absent before: off
    if (!f["symmetry"].empty()) f["symmetry"] >> symmetry;
    m.features_.symmetry = symmetry != 0;
    int pixels = 0;
    if (!f["pixels"].empty()) f["pixels"] >> pixels;
    m.features_.pixels = pixels != 0;
    try {
      m.features_.validate();
    } catch (const OptionError& e) {
      throw bad(std::string("features.") + e.what());
    }
    fs["feature_mean"] >> m.feature_mean_;
    fs["feature_scale"] >> m.feature_scale_;
    fs["pca_mean"] >> m.pca_mean_;
    fs["eigenvectors"] >> m.eigenvectors_;
    fs["component_scale"] >> m.component_scale_;
    fs["reconstruction_median"] >> m.reconstruction_median_;
    fs["target_scale_deg"] >> m.target_scale_deg_;
    fs["confidence_coeffs"] >> m.confidence_coeffs_;
    const int n = pose_feature_count(m.features_);
    const auto row = [&](const cv::Mat& mat, int cols, const char* name) {
      if (mat.type() != CV_32FC1 || mat.rows != 1 || mat.cols != cols) {
        throw bad(std::string("'") + name + "' must be a 1 x " + std::to_string(cols) +
                  " float matrix");
      }
    };
    row(m.feature_mean_, n, "feature_mean");
    row(m.feature_scale_, n, "feature_scale");
    row(m.pca_mean_, n, "pca_mean");
    const int k = m.eigenvectors_.rows;
    if (m.eigenvectors_.type() != CV_32FC1 || m.eigenvectors_.cols != n || k < 1 || k > n) {
      throw bad("'eigenvectors' must be a k x " + std::to_string(n) + " float matrix");
    }
    row(m.component_scale_, k, "component_scale");
    if (m.confidence_coeffs_.type() != CV_64FC1 || m.confidence_coeffs_.rows != 3 ||
        m.confidence_coeffs_.cols != kConfidenceTerms) {
      throw bad("'confidence_coeffs' must be a 3 x 4 double matrix");
    }
    if (!(m.reconstruction_median_ > 0) || !(m.target_scale_deg_ > 0)) {
      throw bad("'reconstruction_median' and 'target_scale_deg' must be > 0");
    }
    if (version >= 5) {
      if (fs["unfamiliar_kernel"].empty()) throw bad("has no 'unfamiliar_kernel' (version 5)");
      fs["unfamiliar_kernel"] >> m.unfamiliar_kernel_;
      if (!(m.unfamiliar_kernel_ >= 0 && m.unfamiliar_kernel_ < 1)) {
        throw bad("'unfamiliar_kernel' must be in [0, 1)");
      }
    }
    for (const cv::Mat* mat : {&m.feature_mean_, &m.feature_scale_, &m.pca_mean_, &m.eigenvectors_,
                               &m.component_scale_, &m.confidence_coeffs_}) {
      if (!cv::checkRange(*mat)) throw bad("holds a non-finite number");
    }
    std::string regressor = "svr";  // version 1: always
    if (version >= 2) fs["regressor"] >> regressor;
    if (regressor == "krr") {
      m.read_kernel_ridge(fs, k, version, bad);
    } else if (regressor == "svr") {
      m.read_svr(fs, k, bad);
    } else if (regressor == "cnn" && version >= 6) {
      m.read_network(fs, version, bad);
    } else {
      throw bad("regressor '" + regressor + "': expected svr, krr or (version 6) cnn");
    }
  } catch (const cv::Exception& e) {
    throw bad(std::string("is not a valid pose model: ") + e.what());
  }
  m.build_run_time_layout();
  return m;
}

PoseEstimator::PoseEstimator(PoseModel model, const PoseCamera& camera,
                             const PoseEstimatorOptions& options)
    : model_(std::move(model)), camera_(camera), options_(options) {
  options_.validate();
  if (!model_.trained()) throw Error("pose estimator: the model is not trained");
  require_option(camera.focal_px > 0 && camera.baseline_m > 0, "camera",
                 str(camera.focal_px) + " px, " + str(camera.baseline_m) + " m",
                 "focal length and baseline > 0");
}

std::optional<PoseEstimate> PoseEstimator::estimate(const cv::Mat& disparity,
                                                    const cv::Mat& measured, const cv::Mat& left,
                                                    const cv::Vec3d& center_left) const {
  const auto t0 = std::chrono::steady_clock::now();
  const PoseFeatureOptions& fo = model_.feature_options();
  const PoseKernels kernels = options_.kernels;
  const auto single = [&]() -> std::optional<PoseEstimate> {
    const std::optional<PoseFeatures> f =
        extract_pose_features(disparity, measured, left, camera_, center_left, fo, true, kernels);
    if (!f || f->measured_share < options_.min_measured_share) return std::nullopt;
    return model_.predict(f->values, f->reference_depth_m, f->measured_share, kernels,
                          options_.mirror_average);
  };
  std::optional<PoseEstimate> e;
  if (model_.aligns() && options_.align) {
    // The first look only gives the window's offset: without weight on the depth cells it
    // skips them. The second look is at the window moved back by the offset (at most
    // max_alignment_m per axis), and with alignment_steps > 1 each further look at the window
    // moved again by the offset the last one predicted.
    const bool depth = model_.uses_depth_cells();
    const std::optional<PoseFeatures> f =
        extract_pose_features(disparity, measured, left, camera_, center_left, fo, depth, kernels);
    if (!f) return std::nullopt;
    const cv::Vec2d offset = model_.predict_window_offset(f->values, kernels);
    // Step k looks at the window moved back by the sum of the offsets predicted so far (each
    // look at a moved window predicts the offset left), at most max_alignment_m per axis from
    // the given centre; a moved window with too little depth ends the steps (none: the first
    // window's estimate as without alignment).
    const double lim = options_.max_alignment_m;
    cv::Vec2d total = offset, next = offset;
    cv::Vec3d angle_sum(0, 0, 0);
    for (int step = 1; step <= options_.alignment_steps; ++step) {
      if (step > 1 && std::abs(next[0]) < options_.alignment_stop_m &&
          std::abs(next[1]) < options_.alignment_stop_m) {
        break;
      }
      const cv::Vec2d move = step == 1 ? offset
                                       : cv::Vec2d(std::clamp(total[0], -lim, lim) + next[0],
                                                   std::clamp(total[1], -lim, lim) + next[1]);
      const cv::Vec3d moved(center_left[0] - std::clamp(move[0], -lim, lim),
                            center_left[1] - std::clamp(move[1], -lim, lim), center_left[2]);
      const std::optional<PoseFeatures> g =
          extract_pose_features(disparity, measured, left, camera_, moved, fo, true, kernels);
      if (!g || g->measured_share < options_.min_measured_share) break;
      e = model_.predict(g->values, g->reference_depth_m, g->measured_share, kernels,
                         options_.mirror_average);
      total = move;
      next = e->window_offset_m;
      angle_sum += e->angles_deg;
      e->aligned = true;
      e->alignment_looks = step;
    }
    if (!e) {
      e = single();
    } else if (options_.average_aligned && e->alignment_looks > 1) {
      e->angles_deg = angle_sum * (1.0 / e->alignment_looks);
    }
    if (e) e->window_offset_m = total;
  } else {
    e = single();
  }
  if (e) e->ms = seconds_since(t0) * 1e3;
  return e;
}

}  // namespace headloc
