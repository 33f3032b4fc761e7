#include "headloc/calib/stereo_calibration.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <cstdio>
#include <memory>

#include <ceres/ceres.h>
#include <ceres/rotation.h>
#include <opencv2/calib3d.hpp>

#include "headloc/core/error.h"
#include "headloc/core/stats.h"
#include "headloc/core/timer.h"

namespace headloc {
namespace {

constexpr int kIntrinsics = 4;  // fx fy cx cy
constexpr int kDistortion = 5;  // k1 k2 p1 p2 k3
constexpr int kPose = 6;        // angle-axis, translation
// calibrateCamera iterations for the initial guess: the joint refinement finishes the job.
constexpr int kInitialIterations = 30;
// A view whose stereo rms exceeds its per-camera (free pose per camera) rms by this factor fits
// each camera but not the rigid pair: the reason then says so.
constexpr double kDesyncRatio = 1.5;

template <typename T>
void project(const T* intr, const T* dist, const T* p, T* uv) {
  const T x = p[0] / p[2];
  const T y = p[1] / p[2];
  const T r2 = x * x + y * y;
  const T radial = T(1) + r2 * (dist[0] + r2 * (dist[1] + r2 * dist[4]));
  const T xd = x * radial + T(2) * dist[2] * x * y + dist[3] * (r2 + T(2) * x * x);
  const T yd = y * radial + dist[2] * (r2 + T(2) * y * y) + T(2) * dist[3] * x * y;
  uv[0] = intr[0] * xd + intr[2];
  uv[1] = intr[1] * yd + intr[3];
}

template <typename T>
void transform(const T* pose, const T* p, T* out) {
  ceres::AngleAxisRotatePoint(pose, p, out);
  out[0] += pose[3];
  out[1] += pose[4];
  out[2] += pose[5];
}

// Left corner: residual = project(K1, D1, left_from_board X) - observed.
struct LeftCornerCost {
  LeftCornerCost(cv::Point3f board_point, cv::Point2f observed)
      : X{board_point.x, board_point.y, board_point.z}, obs{observed.x, observed.y} {}
  template <typename T>
  bool operator()(const T* intr, const T* dist, const T* board_pose, T* r) const {
    const T p_board[3] = {T(X[0]), T(X[1]), T(X[2])};
    T p_left[3], uv[2];
    transform(board_pose, p_board, p_left);
    project(intr, dist, p_left, uv);
    r[0] = uv[0] - T(obs[0]);
    r[1] = uv[1] - T(obs[1]);
    return true;
  }
  double X[3];
  double obs[2];
};

// Right corner: residual = project(K2, D2, right_from_left left_from_board X) - observed.
struct RightCornerCost {
  RightCornerCost(cv::Point3f board_point, cv::Point2f observed)
      : X{board_point.x, board_point.y, board_point.z}, obs{observed.x, observed.y} {}
  template <typename T>
  bool operator()(const T* intr, const T* dist, const T* board_pose, const T* stereo, T* r) const {
    const T p_board[3] = {T(X[0]), T(X[1]), T(X[2])};
    T p_left[3], p_right[3], uv[2];
    transform(board_pose, p_board, p_left);
    transform(stereo, p_left, p_right);
    project(intr, dist, p_right, uv);
    r[0] = uv[0] - T(obs[0]);
    r[1] = uv[1] - T(obs[1]);
    return true;
  }
  double X[3];
  double obs[2];
};

struct Camera {
  std::array<double, kIntrinsics> intr{};
  std::array<double, kDistortion> dist{};
};

using Pose = std::array<double, kPose>;

Pose to_pose(const cv::Matx33d& r, const cv::Vec3d& t) {
  cv::Vec3d aa;
  cv::Rodrigues(r, aa);
  return {aa[0], aa[1], aa[2], t[0], t[1], t[2]};
}

cv::Matx33d pose_rotation(const Pose& p) {
  cv::Matx33d r;
  cv::Rodrigues(cv::Vec3d(p[0], p[1], p[2]), r);
  return r;
}

cv::Vec3d pose_translation(const Pose& p) { return {p[3], p[4], p[5]}; }

Camera to_camera(const cv::Mat& k, const cv::Mat& d) {
  Camera c;
  c.intr = {k.at<double>(0, 0), k.at<double>(1, 1), k.at<double>(0, 2), k.at<double>(1, 2)};
  for (int i = 0; i < kDistortion; ++i)
    c.dist[static_cast<size_t>(i)] = i < static_cast<int>(d.total()) ? d.at<double>(i) : 0.0;
  return c;
}

cv::Matx33d camera_matrix(const Camera& c) {
  return {c.intr[0], 0, c.intr[2], 0, c.intr[1], c.intr[3], 0, 0, 1};
}

cv::Mat distortion_row(const Camera& c) {
  cv::Mat d(1, kDistortion, CV_64F);
  for (int i = 0; i < kDistortion; ++i) d.at<double>(i) = c.dist[static_cast<size_t>(i)];
  return d;
}

// Nearest rotation (Frobenius) to the mean of rotation matrices: the chordal L2 mean.
cv::Matx33d mean_rotation(const std::vector<cv::Matx33d>& rs) {
  cv::Matx33d sum = cv::Matx33d::zeros();
  for (const auto& r : rs) sum += r;
  cv::SVD svd(cv::Mat(sum), cv::SVD::FULL_UV);
  cv::Mat r = svd.u * svd.vt;
  if (cv::determinant(r) < 0) {
    cv::Mat u = svd.u.clone();
    u.col(2) *= -1;
    r = u * svd.vt;
  }
  return cv::Matx33d(r);
}

int opencv_flags(const StereoCalibrationOptions& o) {
  int flags = 0;
  if (!o.free_k1) flags |= cv::CALIB_FIX_K1;
  if (!o.free_k2) flags |= cv::CALIB_FIX_K2;
  if (!o.free_k3) flags |= cv::CALIB_FIX_K3;
  if (!o.free_p1 && !o.free_p2) flags |= cv::CALIB_ZERO_TANGENT_DIST;
  if (o.fix_principal_point) flags |= cv::CALIB_FIX_PRINCIPAL_POINT;
  return flags;
}

struct State {
  Camera left, right;
  Pose stereo{};
  std::vector<Pose> boards;  // one per input view (unused ones are ignored)
};

// A solved problem: kept alive so that the covariance can be computed on the last one.
struct SolveOutcome {
  std::unique_ptr<ceres::Problem> problem;
  ceres::Solver::Summary summary;
  int iterations = 0;
};

class Refiner {
 public:
  Refiner(const std::vector<StereoView>& views, const std::vector<cv::Point3f>& object,
          const StereoCalibrationOptions& options)
      : views_(views), object_(object), options_(options) {}

  // Re-estimates the board pose of view v with the cameras and the stereo transform held fixed.
  void solve_pose(State& s, size_t v) const {
    ceres::Problem problem;
    double* board_pose = s.boards[v].data();
    for (size_t i = 0; i < object_.size(); ++i) {
      problem.AddResidualBlock(
          new ceres::AutoDiffCostFunction<LeftCornerCost, 2, kIntrinsics, kDistortion, kPose>(
              new LeftCornerCost(object_[i], views_[v].left[i])),
          nullptr, s.left.intr.data(), s.left.dist.data(), board_pose);
      problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RightCornerCost, 2, kIntrinsics,
                                                               kDistortion, kPose, kPose>(
                                   new RightCornerCost(object_[i], views_[v].right[i])),
                               nullptr, s.right.intr.data(), s.right.dist.data(), board_pose,
                               s.stereo.data());
    }
    for (double* b : {s.left.intr.data(), s.left.dist.data(), s.right.intr.data(),
                      s.right.dist.data(), s.stereo.data()})
      problem.SetParameterBlockConstant(b);
    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_QR;
    so.max_num_iterations = options_.max_iterations;
    so.logging_type = ceres::SILENT;
    ceres::Solver::Summary summary;
    ceres::Solve(so, &problem, &summary);
  }

  SolveOutcome solve(State& s, const std::vector<bool>& used) const {
    SolveOutcome out;
    out.problem = std::make_unique<ceres::Problem>();
    ceres::Problem& problem = *out.problem;
    ceres::LossFunction* loss = nullptr;
    if (options_.robust_loss_px > 0) loss = new ceres::HuberLoss(options_.robust_loss_px);
    // A shared loss is deleted once: Ceres keeps the set of distinct pointers it owns.
    for (size_t v = 0; v < views_.size(); ++v) {
      if (!used[v]) continue;
      double* board_pose = s.boards[v].data();
      for (size_t i = 0; i < object_.size(); ++i) {
        problem.AddResidualBlock(
            new ceres::AutoDiffCostFunction<LeftCornerCost, 2, kIntrinsics, kDistortion, kPose>(
                new LeftCornerCost(object_[i], views_[v].left[i])),
            loss, s.left.intr.data(), s.left.dist.data(), board_pose);
        problem.AddResidualBlock(new ceres::AutoDiffCostFunction<RightCornerCost, 2, kIntrinsics,
                                                                 kDistortion, kPose, kPose>(
                                     new RightCornerCost(object_[i], views_[v].right[i])),
                                 loss, s.right.intr.data(), s.right.dist.data(), board_pose,
                                 s.stereo.data());
      }
    }
    std::vector<int> fixed_dist;
    const bool free[kDistortion] = {options_.free_k1, options_.free_k2, options_.free_p1,
                                    options_.free_p2, options_.free_k3};
    for (int i = 0; i < kDistortion; ++i)
      if (!free[i]) fixed_dist.push_back(i);
    for (Camera* c : {&s.left, &s.right}) {
      if (fixed_dist.size() == static_cast<size_t>(kDistortion)) {
        problem.SetParameterBlockConstant(c->dist.data());
      } else if (!fixed_dist.empty()) {
        problem.SetManifold(c->dist.data(), new ceres::SubsetManifold(kDistortion, fixed_dist));
      }
      if (options_.fix_principal_point)
        problem.SetManifold(c->intr.data(), new ceres::SubsetManifold(kIntrinsics, {2, 3}));
    }

    ceres::Solver::Options so;
    so.linear_solver_type = ceres::DENSE_SCHUR;
    so.max_num_iterations = options_.max_iterations;
    so.function_tolerance = 1e-12;
    so.gradient_tolerance = 1e-12;
    so.parameter_tolerance = 1e-12;
    so.num_threads = options_.num_threads;
    so.logging_type = ceres::SILENT;
    ceres::Solve(so, &problem, &out.summary);
    out.iterations = static_cast<int>(out.summary.iterations.size());
    return out;
  }

  std::optional<StereoUncertainty> uncertainty(ceres::Problem& problem, State& s,
                                               const ceres::Solver::Summary& summary) const {
    // SPARSE_QR is ten times faster than DENSE_SVD here; DENSE_SVD is the fallback for a Ceres
    // built without SuiteSparse.
    ceres::Covariance::Options co;
    co.algorithm_type = ceres::SPARSE_QR;
    co.num_threads = options_.num_threads;
    auto covariance = std::make_unique<ceres::Covariance>(co);
    std::vector<const double*> blocks = {s.left.intr.data(), s.left.dist.data(),
                                         s.right.intr.data(), s.right.dist.data(), s.stereo.data()};
    std::vector<std::pair<const double*, const double*>> pairs;
    for (const double* b : blocks)
      if (!problem.IsParameterBlockConstant(const_cast<double*>(b))) pairs.emplace_back(b, b);
    if (!covariance->Compute(pairs, &problem)) {
      co.algorithm_type = ceres::DENSE_SVD;
      covariance = std::make_unique<ceres::Covariance>(co);
      if (!covariance->Compute(pairs, &problem)) return std::nullopt;
    }
    // Ceres assumes unit residual variance; scale by the estimated one.
    const int dof = summary.num_residuals_reduced - summary.num_effective_parameters_reduced;
    if (dof <= 0) return std::nullopt;
    const double sigma2 = 2.0 * summary.final_cost / dof;
    auto sd = [&](const double* block, int size) {
      std::vector<double> out(static_cast<size_t>(size), 0.0);
      if (problem.IsParameterBlockConstant(const_cast<double*>(block))) return out;
      std::vector<double> c(static_cast<size_t>(size * size));
      covariance->GetCovarianceBlock(block, block, c.data());
      for (int i = 0; i < size; ++i)
        out[static_cast<size_t>(i)] =
            std::sqrt(std::max(0.0, sigma2 * c[static_cast<size_t>(i * size + i)]));
      return out;
    };
    StereoUncertainty u;
    for (auto [cam, dst] : {std::pair{&s.left, &u.left}, std::pair{&s.right, &u.right}}) {
      const auto i = sd(cam->intr.data(), kIntrinsics);
      dst->fx = i[0];
      dst->fy = i[1];
      dst->cx = i[2];
      dst->cy = i[3];
      const auto d = sd(cam->dist.data(), kDistortion);
      std::copy(d.begin(), d.end(), dst->distortion.begin());
    }
    std::vector<double> c(kPose * kPose);
    covariance->GetCovarianceBlock(s.stereo.data(), s.stereo.data(), c.data());
    for (int i = 0; i < 3; ++i) {
      u.rotation_rad[i] = std::sqrt(std::max(0.0, sigma2 * c[static_cast<size_t>(i * kPose + i)]));
      u.translation_m[i] =
          std::sqrt(std::max(0.0, sigma2 * c[static_cast<size_t>((i + 3) * kPose + i + 3)]));
    }
    const cv::Vec3d t(s.stereo[3], s.stereo[4], s.stereo[5]);
    const cv::Vec3d n = t / cv::norm(t);
    double var_b = 0;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b)
        var_b += n[a] * n[b] * c[static_cast<size_t>((a + 3) * kPose + b + 3)];
    u.baseline_m = std::sqrt(std::max(0.0, sigma2 * var_b));
    return u;
  }

  const std::vector<StereoView>& views_;
  const std::vector<cv::Point3f>& object_;
  const StereoCalibrationOptions& options_;
};

// Squared-error sums of one view under the state: left, right, and the largest corner error.
struct ViewSums {
  double left = 0, right = 0, max = 0;
};

ViewSums view_sums(const State& s, const StereoView& view, const Pose& board,
                   const std::vector<cv::Point3f>& object) {
  ViewSums sums;
  for (size_t i = 0; i < object.size(); ++i) {
    double r[2];
    LeftCornerCost(object[i], view.left[i])(s.left.intr.data(), s.left.dist.data(), board.data(),
                                            r);
    const double el = r[0] * r[0] + r[1] * r[1];
    RightCornerCost(object[i], view.right[i])(s.right.intr.data(), s.right.dist.data(),
                                              board.data(), s.stereo.data(), r);
    const double er = r[0] * r[0] + r[1] * r[1];
    sums.left += el;
    sums.right += er;
    sums.max = std::max({sums.max, std::sqrt(el), std::sqrt(er)});
  }
  return sums;
}

double rms_of(const std::vector<double>& view_rms) {
  double sum = 0;
  for (double r : view_rms) sum += r * r;
  return std::sqrt(sum / static_cast<double>(view_rms.size()));
}

void say(const ProgressFn& progress, const std::string& line) {
  if (progress) progress(line);
}

// The board's corners, after checking the views and options.
std::vector<cv::Point3f> checked_object_points(const std::vector<StereoView>& views,
                                               const BoardSpec& board,
                                               const StereoCalibrationOptions& options) {
  options.validate();
  board.validate();
  if (static_cast<int>(views.size()) < options.min_views)
    throw Error("stereo calibration needs at least " + std::to_string(options.min_views) +
                " views with the board found in both images, got " + std::to_string(views.size()));
  std::vector<cv::Point3f> object = board_object_points(board);
  for (const auto& v : views)
    if (v.left.size() != object.size() || v.right.size() != object.size())
      throw Error("view " + std::to_string(v.index) + " has " + std::to_string(v.left.size()) +
                  " left and " + std::to_string(v.right.size()) + " right corners, the board " +
                  std::to_string(object.size()));
  return object;
}

// Initial estimate: Zhang's method per camera (cv::calibrateCamera), then the mean
// right_from_left over the views. Fills the initial figures and each view's mono_rms_px (the
// view's fit with each camera alone) in result.
State initial_estimate(const std::vector<StereoView>& views, const std::vector<cv::Point3f>& object,
                       cv::Size image_size, const StereoCalibrationOptions& options,
                       StereoCalibrationResult& result) {
  const std::vector<std::vector<cv::Point3f>> object_points(views.size(), object);
  std::vector<std::vector<cv::Point2f>> left_points, right_points;
  for (const auto& v : views) {
    left_points.push_back(v.left);
    right_points.push_back(v.right);
  }
  const int flags = opencv_flags(options);
  const auto criteria =
      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-9);
  cv::Mat k1, d1, k2, d2;
  std::vector<cv::Mat> rl, tl, rr, tr;
  cv::Mat sd_intr, sd_extr, mono_left, mono_right;  // per-view errors of each camera alone
  result.initial_left_rms_px =
      cv::calibrateCamera(object_points, left_points, image_size, k1, d1, rl, tl, sd_intr, sd_extr,
                          mono_left, flags, criteria);
  result.initial_right_rms_px =
      cv::calibrateCamera(object_points, right_points, image_size, k2, d2, rr, tr, sd_intr, sd_extr,
                          mono_right, flags, criteria);
  State s;
  s.left = to_camera(k1, d1);
  s.right = to_camera(k2, d2);
  std::vector<cv::Matx33d> stereo_r;
  cv::Vec3d stereo_t(0, 0, 0);
  for (size_t v = 0; v < views.size(); ++v) {
    cv::Matx33d r_l, r_r;
    cv::Rodrigues(rl[v], r_l);
    cv::Rodrigues(rr[v], r_r);
    const cv::Vec3d t_l(tl[v].ptr<double>()), t_r(tr[v].ptr<double>());
    const cv::Matx33d r_s = r_r * r_l.t();
    stereo_r.push_back(r_s);
    stereo_t += t_r - r_s * t_l;
    s.boards.push_back(to_pose(r_l, t_l));
  }
  s.stereo = to_pose(mean_rotation(stereo_r), stereo_t / static_cast<double>(views.size()));
  result.views.resize(views.size());
  for (size_t v = 0; v < views.size(); ++v) {
    result.views[v].index = views[v].index;
    const double l = mono_left.at<double>(static_cast<int>(v));
    const double r = mono_right.at<double>(static_cast<int>(v));
    result.views[v].mono_rms_px = std::sqrt(0.5 * (l * l + r * r));
  }
  return s;
}

// The reprojection errors of view v under the state.
void score_view(const State& s, const StereoView& view, const Pose& board,
                const std::vector<cv::Point3f>& object, ViewError& e) {
  const double n = static_cast<double>(object.size());
  const ViewSums sums = view_sums(s, view, board, object);
  e.left_rms_px = std::sqrt(sums.left / n);
  e.right_rms_px = std::sqrt(sums.right / n);
  e.rms_px = std::sqrt((sums.left + sums.right) / (2 * n));
  e.max_px = sums.max;
}

// Marks the used views whose rms exceeds max(outlier_factor x median, outlier_min_px) as dropped
// in this round, with the reason. Returns false (nothing dropped) when none is flagged or too few
// views would remain.
bool drop_outlier_views(const std::vector<double>& used_rms, int round,
                        const StereoCalibrationOptions& options, std::vector<bool>& used,
                        StereoCalibrationResult& result, const ProgressFn& progress) {
  const double med = median(used_rms);
  const double limit = std::max(options.outlier_factor * med, options.outlier_min_px);
  std::vector<size_t> flagged;
  for (size_t v = 0; v < used.size(); ++v)
    if (used[v] && result.views[v].rms_px > limit) flagged.push_back(v);
  const int remaining = static_cast<int>(used_rms.size() - flagged.size());
  if (flagged.empty() || remaining < options.min_views) return false;
  for (size_t v : flagged) {
    used[v] = false;
    ViewError& e = result.views[v];
    e.used = false;
    e.dropped_in_round = round;
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "round %d: view rms %.3f px > %.3f px (%.1f x the median view rms %.3f px, "
                  "at least %.3f px)",
                  round, e.rms_px, limit, options.outlier_factor, med, options.outlier_min_px);
    e.reason = buf;
    if (e.rms_px > kDesyncRatio * e.mono_rms_px) {
      std::snprintf(buf, sizeof buf,
                    "; each camera alone fits it to %.3f px: the board probably moved between "
                    "the left and right exposures",
                    e.mono_rms_px);
      e.reason += buf;
    }
    say(progress, "dropping view " + std::to_string(e.index) + ": " + e.reason);
  }
  return true;
}

// Joint refinement of both cameras, the stereo transform and the board poses, dropping outlier
// views between rounds. Returns the last solve (its problem is the one the covariance needs).
SolveOutcome refine(const Refiner& refiner, const std::vector<StereoView>& views,
                    const std::vector<cv::Point3f>& object, const StereoCalibrationOptions& options,
                    State& s, std::vector<bool>& used, StereoCalibrationResult& result,
                    const ProgressFn& progress) {
  SolveOutcome outcome;
  for (int round = 1;; ++round) {
    outcome = refiner.solve(s, used);
    result.rounds = round;
    result.iterations += outcome.iterations;
    std::vector<double> used_rms;
    for (size_t v = 0; v < views.size(); ++v) {
      score_view(s, views[v], s.boards[v], object, result.views[v]);
      if (used[v]) used_rms.push_back(result.views[v].rms_px);
    }
    // Dropped views: their poses are stale after a re-solve; re-estimate them for the report.
    for (size_t v = 0; v < views.size(); ++v) {
      if (used[v]) continue;
      refiner.solve_pose(s, v);
      score_view(s, views[v], s.boards[v], object, result.views[v]);
    }
    if (!options.drop_outliers || round > options.max_outlier_rounds) break;
    char line[200];
    std::snprintf(line, sizeof line, "solve round %d: %zu views, stereo rms %.4f px, %d iterations",
                  round, used_rms.size(), rms_of(used_rms), outcome.iterations);
    say(progress, line);
    if (!drop_outlier_views(used_rms, round, options, used, result, progress)) break;
  }
  return outcome;
}

// The final figures over the used views, the board poses and the parameters.
void fill_result(const State& s, const std::vector<bool>& used, std::size_t corners,
                 [[maybe_unused]] const StereoCalibrationOptions& options,
                 StereoCalibrationResult& result) {
  const double n = static_cast<double>(corners);
  double sum_l = 0, sum_r = 0;
  int used_count = 0;
  for (size_t v = 0; v < used.size(); ++v) {
    if (!used[v]) continue;
    ++used_count;
    sum_l += result.views[v].left_rms_px * result.views[v].left_rms_px * n;
    sum_r += result.views[v].right_rms_px * result.views[v].right_rms_px * n;
    result.board_rotations.push_back(pose_rotation(s.boards[v]));
    result.board_translations.push_back(pose_translation(s.boards[v]));
  }
  assert(used_count >= options.min_views);
  result.left_rms_px = std::sqrt(sum_l / (n * used_count));
  result.right_rms_px = std::sqrt(sum_r / (n * used_count));
  result.rms_px = std::sqrt((sum_l + sum_r) / (2 * n * used_count));
  result.K1 = camera_matrix(s.left);
  result.K2 = camera_matrix(s.right);
  result.D1 = distortion_row(s.left);
  result.D2 = distortion_row(s.right);
  result.R = pose_rotation(s.stereo);
  result.T = pose_translation(s.stereo);
}

}  // namespace

void StereoCalibrationOptions::validate() const {
  require_option(std::isfinite(robust_loss_px) && robust_loss_px >= 0, "calibration.robust_loss_px",
                 std::to_string(robust_loss_px), ">= 0 pixels");
  require_option(outlier_factor > 1, "calibration.outlier_factor", std::to_string(outlier_factor),
                 "> 1");
  require_option(outlier_min_px >= 0, "calibration.outlier_min_px", std::to_string(outlier_min_px),
                 ">= 0 pixels");
  require_option(max_outlier_rounds >= 1, "calibration.max_outlier_rounds",
                 std::to_string(max_outlier_rounds), ">= 1");
  require_option(min_views >= 3, "calibration.min_views", std::to_string(min_views), ">= 3");
  require_option(max_iterations >= 1, "calibration.max_iterations", std::to_string(max_iterations),
                 ">= 1");
  require_option(num_threads >= 1, "calibration.num_threads", std::to_string(num_threads), ">= 1");
}

int StereoCalibrationResult::used_view_count() const {
  return static_cast<int>(
      std::count_if(views.begin(), views.end(), [](const ViewError& v) { return v.used; }));
}

StereoCalibrationResult calibrate_stereo(const std::vector<StereoView>& views,
                                         const BoardSpec& board, cv::Size image_size,
                                         const StereoCalibrationOptions& options,
                                         const ProgressFn& progress) {
  const std::vector<cv::Point3f> object = checked_object_points(views, board, options);
  Stopwatch total;
  StereoCalibrationResult result;
  result.image_size = image_size;

  Stopwatch watch;
  State s = initial_estimate(views, object, image_size, options, result);
  result.initial_ms = watch.elapsed_ms();
  {
    char line[200];
    std::snprintf(line, sizeof line,
                  "initial estimate (calibrateCamera): rms left %.4f px, right %.4f px, baseline "
                  "%.4f m",
                  result.initial_left_rms_px, result.initial_right_rms_px,
                  cv::norm(pose_translation(s.stereo)));
    say(progress, line);
  }

  watch.restart();
  const Refiner refiner(views, object, options);
  std::vector<bool> used(views.size(), true);
  SolveOutcome outcome = refine(refiner, views, object, options, s, used, result, progress);
  result.refine_ms = watch.elapsed_ms();
  if (options.compute_uncertainty) {
    watch.restart();
    result.uncertainty = refiner.uncertainty(*outcome.problem, s, outcome.summary);
    result.covariance_ms = watch.elapsed_ms();
    say(progress, result.uncertainty ? "covariance: parameter uncertainties computed"
                                     : "covariance: rank deficient, no uncertainties");
  }
  fill_result(s, used, object.size(), options, result);
  result.total_ms = total.elapsed_ms();
  return result;
}

}  // namespace headloc
