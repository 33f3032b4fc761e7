// pose_register: the model-based registration (lib/pose/pose_registration.h) on rendered views.
// Renders the views once (PoseDataOptions as pose_curve's --score-render: 3 identities per
// person, seed 1), runs the run-time estimator (window alignment on) for the start, then
// registers the measured head points against the mean head (the head library's neutral mesh)
// for every setting asked for, and prints the error table of each beside the estimator's.
//
//   pose_register --heads ../shared/data/ict-facekit/FaceXModel --identities 0,1,4-25
//       --first-person 50000 --people 60 --views 12 --tukey 0.01,0.02 --yaw-starts 20 ...
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include <boost/program_options.hpp>

#include "headloc/core/error.h"
#include "headloc/pose/pose_estimator.h"
#include "headloc/pose/pose_registration.h"
#include "headloc/testing/head_mesh.h"
#include "headloc/testing/pose_data.h"
#include "headloc/testing/workcell_scene.h"

namespace po = boost::program_options;
using namespace headloc;

namespace {

std::vector<double> parse_list(const std::string& s) {
  std::vector<double> out;
  std::stringstream ss(s);
  std::string item;
  while (std::getline(ss, item, ',')) {
    if (!item.empty()) out.push_back(std::stod(item));
  }
  return out;
}

struct StoredView {
  cv::Mat disparity, ideal;  // crops around the head, CV_32FC1 (+inf unmeasured)
  PoseCamera camera;         // principal point of the crop
  cv::Vec3d center_given, center_true, truth;
  PoseEstimate start;  // the estimator (aligned)
  PoseSample sample;
};

void print_line(const char* name, const std::vector<PoseSample>& views,
                const std::vector<PoseEstimate>& est, bool table) {
  const std::vector<PoseErrorRow> er = pose_error_table(views, est);
  std::printf(
      "%-44s n %d yaw %.1f/%.1f pitch %.1f/%.1f roll %.1f <10 %.0f%%/%.0f%% 1m %.1f/%.1f "
      "2m %.1f/%.1f 3m %.1f/%.1f 4m %.1f/%.1f |yaw| %.1f %.1f %.1f\n",
      name, er[0].n, er[0].mean_abs_deg[0], er[0].sd_abs_deg[0], er[0].mean_abs_deg[1],
      er[0].sd_abs_deg[1], er[0].mean_abs_deg[2], 100 * er[0].within_deg[0],
      100 * er[0].within_deg[1], er[1].mean_abs_deg[0], er[1].mean_abs_deg[1],
      er[2].mean_abs_deg[0], er[2].mean_abs_deg[1], er[3].mean_abs_deg[0], er[3].mean_abs_deg[1],
      er[4].mean_abs_deg[0], er[4].mean_abs_deg[1], er[5].mean_abs_deg[0], er[6].mean_abs_deg[0],
      er[7].mean_abs_deg[0]);
  if (table) std::cout << format_pose_error_table(er);
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  std::string heads_dir = "data/heads", ids = "0,1", model_path = "models/pose_default.yml.gz";
  std::string tukeys = "0.015", yaw_starts = "", priors = "0", points = "300", iters = "12";
  std::string voxels = "0.004";
  int first = 50000, people = 10, views = 12;
  double band = 0.04, coarse = 0, window = 0.26, model_weight = 0;
  int model_stride = 8;
  double scale = 0.23 / 0.235;
  bool table = false, ideal = false, truth_start = false, truth_angles = false,
       truth_centre = false;
  po::options_description desc("pose_register");
  desc.add_options()("help", "")("heads", po::value(&heads_dir))("identities", po::value(&ids))(
      "model", po::value(&model_path))("first-person", po::value(&first))(
      "people", po::value(&people))("views", po::value(&views))("tukey", po::value(&tukeys))(
      "yaw-starts", po::value(&yaw_starts))("prior", po::value(&priors))(
      "points", po::value(&points))("iterations", po::value(&iters))("voxel", po::value(&voxels))(
      "band", po::value(&band))("scale", po::value(&scale))("coarse", po::value(&coarse))(
      "window", po::value(&window))("model-weight", po::value(&model_weight))(
      "model-stride", po::value(&model_stride))("table", po::bool_switch(&table))(
      "ideal", po::bool_switch(&ideal))("truth-start", po::bool_switch(&truth_start))(
      "truth-angles", po::bool_switch(&truth_angles))("truth-centre",
                                                      po::bool_switch(&truth_centre));
  po::variables_map vm;
  po::store(po::parse_command_line(argc, argv, desc), vm);
  po::notify(vm);
  if (vm.count("help")) {
    std::cout << desc;
    return 0;
  }
  try {
    const auto t0 = std::chrono::steady_clock::now();
    const HeadLibrary heads = load_head_library(heads_dir, kIctHeadVertices);
    const SyntheticTextures textures = load_workcell_textures("data/faces");
    const PoseModel model = PoseModel::read(model_path);
    PoseDataOptions d;
    d.scene.threads = 2;
    d.scene.identities_per_person = 3;
    d.base_identities = parse_identity_list(ids, "--identities");
    d.first_person = first;
    d.people = people;
    d.views_per_person = views;
    d.seed = 1;
    std::vector<StoredView> stored;
    PoseEstimatorOptions eo;
    eo.min_measured_share = 0.0;
    const auto on_view = [&](const PoseView& v, const cv::Mat& measured) {
      const PoseCamera cam = PoseCamera::from_rig(v.scene.rig);
      const PoseEstimator est(model, cam, eo);
      const auto e = est.estimate(measured, {}, v.scene.left, v.center_given);
      if (!e) return;
      StoredView s;
      const cv::Vec3d c = v.center_given;
      const double half = 0.25 * cam.focal_px / c[2];
      const double uc = cam.principal_px.x + cam.focal_px * c[0] / c[2];
      const double vc = cam.principal_px.y + cam.focal_px * c[1] / c[2];
      cv::Rect roi(static_cast<int>(uc - half), static_cast<int>(vc - half),
                   static_cast<int>(2 * half), static_cast<int>(2 * half));
      roi &= cv::Rect(0, 0, measured.cols, measured.rows);
      s.disparity = measured(roi).clone();
      s.ideal = v.scene.disparity(roi).clone();
      s.camera = cam;
      s.camera.principal_px -= cv::Point2d(roi.x, roi.y);
      s.center_given = c;
      s.center_true = v.center_true;
      s.truth = v.angles_deg;
      s.start = *e;
      s.sample.angles_deg = v.angles_deg;
      s.sample.depth_m = e->depth_m;
      s.sample.measured_share = e->measured_share;
      stored.push_back(std::move(s));
    };
    make_pose_data(heads, textures, d, {model.feature_options()}, {}, on_view);
    const double render_s =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    std::printf("%zu views with an estimate (rendered in %.0f s)\n", stored.size(), render_s);
    std::vector<PoseSample> samples;
    std::vector<PoseEstimate> starts;
    for (const StoredView& s : stored) {
      samples.push_back(s.sample);
      starts.push_back(s.start);
    }
    print_line("estimator (aligned): the start", samples, starts, table);
    const HeadMesh& mean = *heads.neutral;
    const HeadSurface coarse_surface =
        head_surface_from_mesh(mean.vertices, mean.triangles, model_stride);
    for (double voxel : parse_list(voxels)) {
      const auto tb = std::chrono::steady_clock::now();
      const HeadDistanceField field(head_surface_from_mesh(mean.vertices, mean.triangles), voxel,
                                    band);
      std::printf(
          "distance field: voxel %.3f m, band %.3f m, built in %.0f ms\n", voxel, band,
          1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - tb).count());
      for (double tk : parse_list(tukeys)) {
        for (double pr : parse_list(priors)) {
          for (double np : parse_list(points)) {
            for (double ni : parse_list(iters)) {
              PoseRegistrationOptions ro;
              ro.tukey_m = tk;
              ro.rotation_prior = pr;
              ro.max_points = static_cast<int>(np);
              ro.iterations = static_cast<int>(ni);
              ro.scale = scale;
              ro.coarse_tukey_m = coarse;
              ro.window_m = window;
              ro.model_cost_weight = model_weight;
              ro.yaw_starts_deg = parse_list(yaw_starts);
              std::vector<PoseEstimate> out = starts;
              int failed = 0;
              const auto tr = std::chrono::steady_clock::now();
              double inl = 0, npts = 0;
              for (size_t i = 0; i < stored.size(); ++i) {
                const StoredView& s = stored[i];
                const cv::Vec3d c0 = truth_start || truth_centre
                                         ? s.center_true
                                         : cv::Vec3d(s.center_given[0] - s.start.window_offset_m[0],
                                                     s.center_given[1] - s.start.window_offset_m[1],
                                                     s.center_given[2]);
                const cv::Vec3d a0 = truth_start || truth_angles ? s.truth : s.start.angles_deg;
                const auto r = register_head_pose(ideal ? s.ideal : s.disparity, {}, s.camera, c0,
                                                  a0, field, ro, &coarse_surface);
                if (!r) {
                  ++failed;
                  continue;
                }
                out[i].angles_deg = r->angles_deg;
                inl += r->inliers;
                npts += r->points;
              }
              const double us =
                  1e6 *
                  std::chrono::duration<double>(std::chrono::steady_clock::now() - tr).count() /
                  std::max<size_t>(1, stored.size());
              char name[160];
              std::snprintf(name, sizeof name,
                            "reg tk %.3f pr %g pts %d it %d (%d failed, %.0f us)", tk, pr,
                            ro.max_points, ro.iterations, failed, us);
              print_line(name, samples, out, table);
              std::printf("   mean points %.0f inliers %.0f\n",
                          npts / std::max<size_t>(1, stored.size() - failed),
                          inl / std::max<size_t>(1, stored.size() - failed));
            }
          }
        }
      }
    }
  } catch (const std::exception& e) {
    std::cerr << "pose_register: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
