// Calibration of the real chessboard pairs in data/calib (see data/calib/SOURCE.txt). Corners are
// detected once per set for the whole program.
#include <gtest/gtest.h>

#include <filesystem>
#include <map>

#include <yaml-cpp/yaml.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgcodecs.hpp>

#include "headloc/calib/calibrate_files.h"
#include "headloc/calib/outputs.h"
#include "headloc/calib/report.h"
#include "headloc/core/error.h"
#include "headloc/core/timer.h"

namespace headloc {
namespace {

constexpr double kTargetRmsPx = 0.215;      // issue 3: OpenCV's stereoCalibrate, 5x5 window
constexpr double kTargetEpipolarPx = 0.25;  // vertical misalignment after rectification, rms
constexpr double kSourishgBaselineM = 0.094;
constexpr double kBaselineRelTol = 0.03;
constexpr double kMinRectifiedCoverage = 0.9;  // share of rectified pixels that show the scene
constexpr double kPeerRmsSlack = 1e-3;         // our rms may exceed OpenCV's by this factor at most

struct RealSet {
  BoardSpec board;
  DetectedViews detected;
  CalibrateOutcome outcome;
};

// Each set is detected and calibrated once per test process (ctest runs every TEST in its own
// process, so the checks are grouped into three TESTs).
const RealSet& set(const std::string& name) {
  static std::map<std::string, RealSet> sets;
  auto it = sets.find(name);
  if (it != sets.end()) return it->second;
  RealSet s;
  s.board = parse_board("9x6", name == "opencv-samples" ? 0.025 : 0.02423);
  const std::string dir = std::string(HEADLOC_SOURCE_DIR) + "/data/calib/" + name;
  const auto pairs = match_pairs(expand_glob(dir + "/left*.jpg", "--left"),
                                 expand_glob(dir + "/right*.jpg", "--right"));
  s.detected = detect_views(pairs, s.board, DetectionOptions{}, 3);
  s.outcome = calibrate_views(s.detected, s.board, StereoCalibrationOptions{},
                              RectificationMethod::kFusiello);
  return sets.emplace(name, std::move(s)).first->second;
}

void OpenCVSamplesMeetTheTargets() {
  const RealSet& s = set("opencv-samples");
  EXPECT_EQ(s.detected.views.size(), 13u);
  EXPECT_LE(s.outcome.calibration.rms_px, kTargetRmsPx);
  EXPECT_LT(s.outcome.epipolar.rms_px, kTargetEpipolarPx);
  // One pair stands above the rest (issue 3) and is dropped with a reason.
  EXPECT_EQ(s.outcome.calibration.used_view_count(), 12);
  ::testing::Test::RecordProperty("stereo_rms_px", std::to_string(s.outcome.calibration.rms_px));
  ::testing::Test::RecordProperty("epipolar_rms_px", std::to_string(s.outcome.epipolar.rms_px));
}

void SourishgMeetsTheTargetsAndTheBaseline() {
  const RealSet& s = set("sourishg-set1");
  EXPECT_EQ(s.detected.views.size() + s.detected.skipped.size(), 29u);
  EXPECT_LE(s.outcome.calibration.rms_px, kTargetRmsPx);
  EXPECT_LT(s.outcome.epipolar.rms_px, kTargetEpipolarPx);
  EXPECT_NEAR(s.outcome.rig.baseline_m() / kSourishgBaselineM, 1.0, kBaselineRelTol);
  EXPECT_EQ(s.outcome.rig.image_size, cv::Size(640, 360));
  for (const auto& v : s.outcome.calibration.views)
    if (!v.used) {
      EXPECT_FALSE(v.reason.empty());
    }
}

// The same corners through cv::calibrateCamera + cv::stereoCalibrate (all views, same model).
void NoWorseThanOpenCVStereoCalibrateOnTheSameCorners() {
  for (const std::string name : {"opencv-samples", "sourishg-set1"}) {
    const RealSet& s = set(name);
    const auto object = board_object_points(s.board);
    std::vector<std::vector<cv::Point3f>> obj(s.detected.views.size(), object);
    std::vector<std::vector<cv::Point2f>> l, r;
    for (const auto& v : s.detected.views) {
      l.push_back(v.left);
      r.push_back(v.right);
    }
    Stopwatch watch;
    cv::Mat k1, d1, k2, d2, rot, t, e, f;
    std::vector<cv::Mat> rv, tv;
    cv::calibrateCamera(obj, l, s.detected.image_size, k1, d1, rv, tv);
    cv::calibrateCamera(obj, r, s.detected.image_size, k2, d2, rv, tv);
    const double cv_rms = cv::stereoCalibrate(
        obj, l, r, k1, d1, k2, d2, s.detected.image_size, rot, t, e, f,
        cv::CALIB_USE_INTRINSIC_GUESS,
        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-9));
    const double cv_ms = watch.elapsed_ms();
    StereoCalibrationOptions keep;
    keep.drop_outliers = false;
    keep.compute_uncertainty = false;
    const auto ours = calibrate_stereo(s.detected.views, s.board, s.detected.image_size, keep);
    EXPECT_LE(ours.rms_px, cv_rms * (1 + kPeerRmsSlack)) << name;
    EXPECT_NEAR(cv::norm(ours.T) / cv::norm(t), 1.0, 0.01) << name;
    std::printf(
        "[ %s ] all views: headloc rms %.4f px in %.1f ms, OpenCV rms %.4f px in %.1f ms; "
        "rms ratio %.4f, time ratio %.2f\n",
        name.c_str(), ours.rms_px, ours.total_ms, cv_rms, cv_ms, ours.rms_px / cv_rms,
        ours.total_ms / cv_ms);
  }
}

void FusielloAndOpenCVRectificationAgree() {
  for (const std::string name : {"opencv-samples", "sourishg-set1"}) {
    const RealSet& s = set(name);
    std::vector<StereoView> used;
    for (size_t i = 0; i < s.detected.views.size(); ++i)
      if (s.outcome.calibration.views[i].used) used.push_back(s.detected.views[i]);
    const Rig fus_rig = make_rig(s.outcome.calibration, RectificationMethod::kFusiello);
    const Rig ocv_rig = make_rig(s.outcome.calibration, RectificationMethod::kOpenCV);
    const EpipolarError fus = epipolar_error(fus_rig, used);
    const EpipolarError ocv = epipolar_error(ocv_rig, used);
    const RectifiedCoverage fus_cov = rectified_coverage(fus_rig);
    const RectifiedCoverage ocv_cov = rectified_coverage(ocv_rig);
    // Fusiello keeps the cameras' mean focal length; OpenCV (alpha -1) rescales it.
    EXPECT_NEAR(fus_rig.focal_px() / s.outcome.calibration.K1(0, 0), 1.0, 0.02) << name;
    EXPECT_GT(std::min(fus_cov.left, fus_cov.right), kMinRectifiedCoverage) << name;
    std::printf(
        "[ %s ] focal: fusiello %.2f px, opencv %.2f px; valid rectified pixels: fusiello "
        "%.3f / %.3f, opencv %.3f / %.3f\n",
        name.c_str(), fus_rig.focal_px(), ocv_rig.focal_px(), fus_cov.left, fus_cov.right,
        ocv_cov.left, ocv_cov.right);
    EXPECT_LT(fus.rms_px, kTargetEpipolarPx) << name;
    EXPECT_LT(ocv.rms_px, kTargetEpipolarPx) << name;
    std::printf("[ %s ] epipolar rms: fusiello %.4f px (max %.4f), opencv %.4f px (max %.4f)\n",
                name.c_str(), fus.rms_px, fus.max_px, ocv.rms_px, ocv.max_px);
  }
}

void ReportReadsBack() {
  const RealSet& s = set("opencv-samples");
  const auto path = std::filesystem::path(HEADLOC_BINARY_DIR) / "calib_real_report.json";
  write_report(s.outcome.report, path);
  const CalibrationReport back = read_report(path);
  const CalibrationReport& r = s.outcome.report;
  EXPECT_DOUBLE_EQ(back.stereo_rms_px, r.stereo_rms_px);
  EXPECT_EQ(back.board.cols, 9);
  EXPECT_EQ(back.image_size, r.image_size);
  ASSERT_EQ(back.views.size(), r.views.size());
  for (size_t i = 0; i < r.views.size(); ++i) {
    EXPECT_EQ(back.views[i].index, r.views[i].index);
    EXPECT_EQ(back.views[i].used, r.views[i].used);
    EXPECT_EQ(back.views[i].reason, r.views[i].reason);
    EXPECT_DOUBLE_EQ(back.views[i].rms_px, r.views[i].rms_px);
    EXPECT_DOUBLE_EQ(back.views[i].mono_rms_px, r.views[i].mono_rms_px);
  }
  ASSERT_TRUE(back.uncertainty.has_value());
  EXPECT_DOUBLE_EQ(back.uncertainty->left.fx, r.uncertainty->left.fx);
  EXPECT_DOUBLE_EQ(back.uncertainty->baseline_m, r.uncertainty->baseline_m);
  EXPECT_EQ(back.rectification_method, "fusiello");
  EXPECT_DOUBLE_EQ(back.epipolar.rms_px, r.epipolar.rms_px);
  EXPECT_DOUBLE_EQ(back.rectified_valid.right, r.rectified_valid.right);
  EXPECT_GT(r.rectified_valid.left, kMinRectifiedCoverage);
  EXPECT_EQ(back.K1, r.K1);
  EXPECT_EQ(back.T, r.T);
  EXPECT_EQ(back.D2, r.D2);
}

void MalformedReportsAreErrors() {
  const std::string good = report_to_json(set("opencv-samples").outcome.report);
  for (const std::string& bad : {std::string("{"), std::string("[]"), std::string("{\"board\": 1}"),
                                 good.substr(0, good.size() / 2)}) {
    try {
      report_from_json(bad, "r.json");
      ADD_FAILURE() << "accepted: " << bad.substr(0, 40);
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind("r.json: not a calibration report", 0), 0u) << e.what();
    }
  }
  EXPECT_THROW(read_report("/nonexistent/report.json"), FileError);
}

void RosCameraInfoReadsBack() {
  const Rig& rig = set("sourishg-set1").outcome.rig;
  const YAML::Node left = YAML::Load(ros_camera_info_yaml(rig, RigSide::kLeft, "left"));
  const YAML::Node right = YAML::Load(ros_camera_info_yaml(rig, RigSide::kRight, "right"));
  EXPECT_EQ(left["image_width"].as<int>(), 640);
  EXPECT_EQ(left["image_height"].as<int>(), 360);
  EXPECT_EQ(left["distortion_model"].as<std::string>(), "plumb_bob");
  EXPECT_EQ(left["distortion_coefficients"]["data"].size(), 5u);
  EXPECT_NEAR(left["camera_matrix"]["data"][0].as<double>(), rig.K1(0, 0), 1e-6);
  const YAML::Node p = right["projection_matrix"]["data"];
  ASSERT_EQ(p.size(), 12u);
  // Tx = -fx * baseline.
  EXPECT_NEAR(-p[3].as<double>() / p[0].as<double>(), rig.baseline_m(), 1e-9);
  EXPECT_NEAR(right["rectification_matrix"]["data"][4].as<double>(), rig.R2(1, 1), 1e-9);
}

void RigAndPreviewAreWritten() {
  const RealSet& s = set("sourishg-set1");
  const auto dir = std::filesystem::path(HEADLOC_BINARY_DIR) / "calib_real_outputs";
  std::filesystem::create_directories(dir);
  CalibrateOptions o;
  o.left_glob = o.right_glob = "unused";
  o.board = s.board;
  o.out = dir / "rig.yml";
  o.preview = dir / "preview.png";
  o.ros_dir = dir;
  write_outputs(s.outcome, s.detected, o);
  const Rig back = read_rig(o.out);
  EXPECT_NEAR(back.rms, s.outcome.calibration.rms_px, 1e-12);
  EXPECT_NEAR(back.baseline_m(), s.outcome.rig.baseline_m(), 1e-12);
  const cv::Mat preview = cv::imread(o.preview.string());
  EXPECT_EQ(preview.size(), cv::Size(2 * 640, 360));
  EXPECT_TRUE(std::filesystem::exists(dir / "left.yaml"));
  EXPECT_TRUE(std::filesystem::exists(dir / "right.yaml"));
}

TEST(RealData, OpenCVSamples) {
  OpenCVSamplesMeetTheTargets();
  ReportReadsBack();
  MalformedReportsAreErrors();
}

TEST(RealData, Sourishg) {
  SourishgMeetsTheTargetsAndTheBaseline();
  RosCameraInfoReadsBack();
  RigAndPreviewAreWritten();
}

TEST(RealData, AgainstOpenCVOnTheSameCorners) {
  NoWorseThanOpenCVStereoCalibrateOnTheSameCorners();
  FusielloAndOpenCVRectificationAgree();
}

}  // namespace
}  // namespace headloc
