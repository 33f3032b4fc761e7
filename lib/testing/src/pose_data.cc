#include "headloc/testing/pose_data.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>
#include <string>

#include "headloc/core/error.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/sensor_effects.h"

namespace headloc {
namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

std::uint64_t mix(std::uint64_t a, std::uint64_t b) {
  std::uint64_t x = a * 0x9E3779B97F4A7C15ull + b + 0x632BE59BD9B4E019ull;
  x ^= x >> 31;
  x *= 0xD6E9B11A4D2B3F35ull;
  x ^= x >> 29;
  return x;
}

struct Draw {
  std::mt19937_64 rng;
  explicit Draw(std::uint64_t seed) : rng(seed) {}
  double uni(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); }
  double normal(double sd) { return std::normal_distribution<double>(0.0, sd)(rng); }
  int pick(int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); }
};

std::string str(double v) { return std::to_string(v); }

}  // namespace

void PoseSceneOptions::validate() const {
  require_option(min_depth_m >= 0.5 && max_depth_m <= 6 && min_depth_m <= max_depth_m,
                 "min_depth_m, max_depth_m", str(min_depth_m) + ", " + str(max_depth_m),
                 "0.5 <= min <= max <= 6");
  require_option(max_yaw_deg >= 0 && max_yaw_deg <= 90, "max_yaw_deg", str(max_yaw_deg), "0..90");
  require_option(max_pitch_deg >= 0 && max_pitch_deg <= 45, "max_pitch_deg", str(max_pitch_deg),
                 "0..45");
  require_option(max_roll_deg >= 0 && max_roll_deg <= 45, "max_roll_deg", str(max_roll_deg),
                 "0..45");
  require_option(image_size.width >= 64 && image_size.width <= 1024 && image_size.height >= 64 &&
                     image_size.height <= 1024,
                 "image_size",
                 std::to_string(image_size.width) + "x" + std::to_string(image_size.height),
                 "64..1024 each");
  require_option(min_focal_px > 0 && min_focal_px <= max_focal_px, "min_focal_px, max_focal_px",
                 str(min_focal_px) + ", " + str(max_focal_px), "0 < min <= max");
  require_option(min_baseline_m >= 0.01 && min_baseline_m <= max_baseline_m && max_baseline_m <= 2,
                 "min_baseline_m, max_baseline_m", str(min_baseline_m) + ", " + str(max_baseline_m),
                 "0.01 <= min <= max <= 2");
  require_option(headwear_probability >= 0 && headwear_probability <= 1, "headwear_probability",
                 str(headwear_probability), "0..1");
  require_option(center_error_m >= 0, "center_error_m", str(center_error_m), ">= 0");
  require_option(threads >= 1 && threads <= 64, "threads", std::to_string(threads), "1..64");
  require_option(identities_per_person >= 0, "identities_per_person",
                 std::to_string(identities_per_person), ">= 0");
}

void PoseDataOptions::validate() const {
  scene.validate();
  require_option(!base_identities.empty(), "base_identities", "empty", "at least one");
  require_option(people >= 1, "people", std::to_string(people), ">= 1");
  require_option(views_per_person >= 1, "views_per_person", std::to_string(views_per_person),
                 ">= 1");
  require_option(first_person >= 0, "first_person", std::to_string(first_person), ">= 0");
  require_option(jitter_copies >= 0 && jitter_copies <= 16, "jitter_copies",
                 std::to_string(jitter_copies), "0..16");
  require_option(jitter_sd_m >= 0 && jitter_sd_m <= 0.1, "jitter_sd_m", str(jitter_sd_m), "0..0.1");
  require_option(test_shift_m >= 0 && test_shift_m <= 0.1, "test_shift_m", str(test_shift_m),
                 "0..0.1");
}

PoseView render_pose_view(const HeadLibrary& heads, const std::vector<int>& base_identities,
                          int person, int view, std::uint64_t seed,
                          const SyntheticTextures& textures, const PoseSceneOptions& o) {
  o.validate();
  if (!heads.neutral || heads.identities.empty()) throw Error("pose view: no head meshes loaded");
  if (textures.surfaces.empty()) throw Error("pose view: no surface textures loaded");
  // The person: mesh mix, skin, hair, headwear (fixed by seed and person).
  Draw pd(mix(seed, static_cast<std::uint64_t>(person) + 1));
  std::vector<int> chosen = base_identities;
  const int per_person = o.identities_per_person;
  if (per_person > 0 && per_person < static_cast<int>(chosen.size())) {
    // Its own stream, so that the draws below stay those of a person mixing every identity.
    Draw pick(mix(mix(seed, 0x1D5ull), static_cast<std::uint64_t>(person) + 1));
    std::shuffle(chosen.begin(), chosen.end(), pick.rng);
    chosen.resize(static_cast<size_t>(per_person));
    std::sort(chosen.begin(), chosen.end());
  }
  std::vector<const HeadMesh*> ids;
  std::vector<double> w;
  for (int i : chosen) {
    if (i < 0 || i >= static_cast<int>(heads.identities.size())) {
      throw OptionError("base_identities: " + std::to_string(i) + " is not an identity (0.." +
                        std::to_string(heads.identities.size() - 1) + ")");
    }
    ids.push_back(heads.identities[static_cast<size_t>(i)].get());
    w.push_back(pd.normal(0.8));
  }
  SyntheticPerson p;
  p.head_mesh = 0;
  p.head_height_m = pd.uni(0.215, 0.245);
  const cv::Vec3b tone = monk_skin_tone(pd.pick(1, 10));
  for (int c = 0; c < 3; ++c) p.skin_bgr[c] = tone[c];
  const int hair = pd.pick(8, 110);
  p.hair_bgr = cv::Vec3b(static_cast<uchar>(hair * 0.7), static_cast<uchar>(hair * 0.85),
                         static_cast<uchar>(hair));
  p.hair = pd.uni(0, 1) < 0.9;
  const double hw = pd.uni(0, 1);
  p.headwear = hw >= o.headwear_probability
                   ? SyntheticHeadwear::kNone
                   : (hw < o.headwear_probability / 2 ? SyntheticHeadwear::kCap
                                                      : SyntheticHeadwear::kHardHat);
  p.albedo_seed = pd.rng();
  p.height_m = pd.uni(1.55, 1.95);
  const int clothes = pd.pick(0, static_cast<int>(textures.surfaces.size()) - 1);

  // The view: pose, distance, camera, light.
  Draw d(
      mix(mix(seed, static_cast<std::uint64_t>(person) + 1), static_cast<std::uint64_t>(view) + 1));
  PoseView out;
  const double yaw = d.uni(-o.max_yaw_deg, o.max_yaw_deg);
  const double pitch = d.uni(-o.max_pitch_deg, o.max_pitch_deg);
  const double roll = d.uni(-o.max_roll_deg, o.max_roll_deg);
  out.angles_deg = {yaw, pitch, roll};
  const double body = yaw * d.uni(0.3, 1.0);
  p.yaw_rad = body * kDeg;
  p.head_yaw_rad = (yaw - body) * kDeg;
  p.head_pitch_rad = -pitch * kDeg;
  p.head_roll_rad = roll * kDeg;
  p.clothes_index = clothes;

  SyntheticSceneOptions s;
  s.image_size = o.image_size;
  s.focal_px = d.uni(o.min_focal_px, o.max_focal_px);
  s.baseline_m = d.uni(o.min_baseline_m, o.max_baseline_m);
  const double depth = d.uni(o.min_depth_m, o.max_depth_m);
  // Lateral place: the head projects within the middle of the image's right part (the left
  // max_disparity columns have no match in the right view).
  const double u_share = d.uni(0.1, 0.25);  // of the width right of the centre
  const double x = u_share * o.image_size.width * depth / s.focal_px;
  const double v_share = d.uni(-0.08, 0.08);
  p.floor_xy_m = {x, depth};
  const double head_z = p.height_m - p.head_height_m / 2;
  s.camera_height_m = head_z + v_share * o.image_size.height * depth / s.focal_px;
  // The camera is level; the head centre is v_share of the height above or below the centre
  // row. The pitch relative to the head-to-camera ray is then off by atan(that / depth), under
  // 3 degrees at 256 rows and f 440: taken into the truth below.
  s.tilt_rad = 0.0;
  s.room_depth_m = depth + d.uni(1.0, 4.0);
  s.room_half_width_m = d.uni(2.0, 4.0);
  const int nt = static_cast<int>(textures.surfaces.size());
  s.floor_texture = d.pick(0, nt - 1);
  s.back_wall_texture = d.pick(0, nt - 1);
  s.side_wall_texture = d.pick(0, nt - 1);
  s.light_ambient = d.uni(0.45, 0.85);
  s.light_dir = {d.uni(-0.8, 0.8), d.uni(-1.0, -0.2), d.uni(0.3, 1.2)};
  s.brightness = d.uni(0.7, 1.2);
  s.noise_sigma = d.uni(0.5, 2.0);
  s.head_meshes = {std::make_shared<const HeadMesh>(mix_head_meshes(*heads.neutral, ids, w))};
  s.people = {p};
  s.seed = d.rng();
  s.threads = o.threads;
  // The camera sits above (+) or below the head centre by h: seen from the head, the camera is
  // at elevation atan(h / horizontal distance). A level face then looks that much below the ray
  // (pitch relative to the ray = pitch - elevation); yaw and roll are unchanged to first order.
  const double elevation_deg = std::atan2(s.camera_height_m - head_z, std::hypot(x, depth)) / kDeg;
  out.angles_deg[1] = pitch - elevation_deg;

  out.scene = render_scene(s, textures);
  if (o.sensor_effects) {
    const SensorEffects fx = realistic_sensor_effects(d.rng());
    StereoPair pair{out.scene.left, out.scene.right, {}, {}};
    SensorEffectsResult r = apply_sensor_effects(pair, out.scene.rig, fx, d.rng());
    out.scene.left = r.left;
    out.scene.right = r.right;
  }
  out.center_true = out.scene.heads.at(0).center_left;
  const double e = o.center_error_m;
  out.center_given = out.center_true + cv::Vec3d(d.normal(e), d.normal(e), d.normal(2 * e));
  return out;
}

PoseDataSet make_pose_data(
    const HeadLibrary& heads, const SyntheticTextures& textures, const PoseDataOptions& options,
    const std::vector<PoseFeatureOptions>& feature_sets,
    const std::function<void(const std::string&)>& progress,
    const std::function<void(const PoseView&, const cv::Mat& measured_disparity)>& on_view) {
  options.validate();
  if (feature_sets.empty()) throw Error("pose data: no feature set");
  const auto t0 = std::chrono::steady_clock::now();
  const PoseSceneOptions& so = options.scene;
  DisparityOptions disp = LocatePipelineOptions::workcell_defaults().disparity;
  // Cover the nearest head: f B / z_min, rounded up to 16.
  const double d_max = so.max_focal_px * so.max_baseline_m / so.min_depth_m;
  disp.max_disparity = std::max(disp.max_disparity, (static_cast<int>(d_max) / 16 + 1) * 16);
  disp.threads = so.threads;
  require_option(disp.max_disparity < so.image_size.width, "scene.image_size",
                 std::to_string(so.image_size.width),
                 "wider than the disparity range " + std::to_string(disp.max_disparity));
  DisparityEngine engine(disp);
  PoseDataSet out;
  out.samples.resize(feature_sets.size());
  const int total = options.people * options.views_per_person;
  for (int k = 0; k < options.people; ++k) {
    const int person = options.first_person + k;
    for (int v = 0; v < options.views_per_person; ++v) {
      const PoseView view =
          render_pose_view(heads, options.base_identities, person, v, options.seed, textures, so);
      const DisparityResult& dr = engine.compute(view.scene.left, view.scene.right);
      const PoseCamera cam = PoseCamera::from_rig(view.scene.rig);
      if (on_view) on_view(view, dr.measured);
      // The features of every set at one head centre, and of the view's mirror image; a centre
      // whose features fail in any set is left out of all (samples[s][i] stay the same view).
      const auto add_centre = [&](const cv::Vec3d& centre, bool jittered) -> bool {
        std::vector<PoseSample> got;
        for (const PoseFeatureOptions& fo : feature_sets) {
          const auto f =
              options.ideal_depth
                  ? extract_pose_features(view.scene.disparity, {}, view.scene.left, cam, centre,
                                          fo)
                  : extract_pose_features(dr.disparity, dr.valid, view.scene.left, cam, centre, fo);
          if (!f) break;
          PoseSample s;
          s.features = f->values;
          s.angles_deg = view.angles_deg;
          s.depth_m = f->reference_depth_m;
          s.measured_share = f->measured_share;
          s.identity = person;
          s.jittered = jittered;
          s.window_offset_m = centre - view.center_true;
          got.push_back(std::move(s));
        }
        const bool ok = got.size() == feature_sets.size();
        if (ok) {
          for (size_t i = 0; i < got.size(); ++i) out.samples[i].push_back(std::move(got[i]));
        }
        if (!options.mirror) return ok;
        // u' = W - 1 - u with c_x' = W - 1 - c_x: the centre's x changes sign, y and z stay.
        PoseCamera mcam = cam;
        mcam.principal_px.x = view.scene.left.cols - 1 - cam.principal_px.x;
        const cv::Vec3d mc(-centre[0], centre[1], centre[2]);
        cv::Mat ml, md, mv;
        cv::flip(view.scene.left, ml, 1);
        cv::flip(options.ideal_depth ? view.scene.disparity : dr.disparity, md, 1);
        if (!options.ideal_depth) cv::flip(dr.valid, mv, 1);
        std::vector<PoseSample> mirrored;
        for (const PoseFeatureOptions& fo : feature_sets) {
          const auto f = extract_pose_features(md, mv, ml, mcam, mc, fo);
          if (!f) break;
          PoseSample s;
          s.features = f->values;
          s.angles_deg = {-view.angles_deg[0], view.angles_deg[1], -view.angles_deg[2]};
          s.depth_m = f->reference_depth_m;
          s.measured_share = f->measured_share;
          s.identity = person;
          s.jittered = jittered;
          const cv::Vec3d off = centre - view.center_true;
          s.window_offset_m = {-off[0], off[1], off[2]};
          mirrored.push_back(std::move(s));
        }
        if (mirrored.size() == feature_sets.size()) {
          for (size_t i = 0; i < mirrored.size(); ++i) {
            out.samples[i].push_back(std::move(mirrored[i]));
          }
        }
        return ok;
      };
      ++out.views;
      if (!add_centre(view.center_given, false)) ++out.dropped;
      if (options.jitter_copies > 0) {
        // Jittered copies: the same view at other head centres drawn like the locator's error
        // (truth + N(0, sd) per axis, depth 2 sd), from their own stream so that the views
        // themselves do not change.
        Draw jd(mix(mix(mix(options.seed, 0x717Eull), static_cast<std::uint64_t>(person) + 1),
                    static_cast<std::uint64_t>(v) + 1));
        const double e = options.jitter_sd_m;
        for (int c = 0; c < options.jitter_copies; ++c) {
          const cv::Vec3d centre =
              view.center_true + cv::Vec3d(jd.normal(e), jd.normal(e), jd.normal(2 * e));
          add_centre(centre, true);
        }
      }
      if (options.test_shift_m > 0) {
        const double e = options.test_shift_m;
        for (const cv::Vec3d& d :
             {cv::Vec3d(-e, 0, 0), cv::Vec3d(e, 0, 0), cv::Vec3d(0, -e, 0), cv::Vec3d(0, e, 0),
              cv::Vec3d(0, 0, -2 * e), cv::Vec3d(0, 0, 2 * e)}) {
          add_centre(view.center_given + d, true);
        }
      }
      if (progress && (out.views % 50 == 0 || out.views == total)) {
        const double sec =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        progress("rendered " + std::to_string(out.views) + "/" + std::to_string(total) +
                 " views (" + std::to_string(out.dropped) + " without features), " +
                 std::to_string(static_cast<int>(sec)) + " s");
      }
    }
  }
  out.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return out;
}

std::vector<int> parse_identity_list(const std::string& text, const std::string& option) {
  const auto bad = [&] {
    return OptionError(option + " = '" + text + "': expected indices like 0,1,4-25");
  };
  const auto number = [&](const std::string& item) {
    if (item.empty() || item.size() > 6 ||
        !std::all_of(item.begin(), item.end(), [](char c) { return c >= '0' && c <= '9'; })) {
      throw bad();
    }
    return std::stoi(item);
  };
  std::vector<int> out;
  size_t start = 0;
  while (start <= text.size()) {
    const size_t end = std::min(text.find(',', start), text.size());
    const std::string item = text.substr(start, end - start);
    const size_t dash = item.find('-');
    if (dash == std::string::npos) {
      out.push_back(number(item));
    } else {
      const int a = number(item.substr(0, dash)), b = number(item.substr(dash + 1));
      if (b < a) throw bad();
      for (int i = a; i <= b; ++i) out.push_back(i);
    }
    start = end + 1;
  }
  if (out.empty()) throw bad();
  return out;
}

namespace {
constexpr const char* kSamplesFormat = "headloc-pose-samples";
constexpr int kSamplesVersion = 3;  // 2 added the window offset (meta columns 6-8), 3 jittered (9)
}  // namespace

void write_pose_samples(const std::filesystem::path& path,
                        const std::vector<std::vector<PoseSample>>& sets) {
  cv::FileStorage fs(path.string(), cv::FileStorage::WRITE);
  if (!fs.isOpened()) throw FileError(path, "cannot be opened for writing");
  fs << "format" << kSamplesFormat << "version" << kSamplesVersion;
  fs << "sets" << static_cast<int>(sets.size());
  for (size_t s = 0; s < sets.size(); ++s) {
    const std::vector<PoseSample>& v = sets[s];
    const int n = v.empty() ? 0 : v[0].features.cols;
    cv::Mat x(static_cast<int>(v.size()), n, CV_32F), meta(static_cast<int>(v.size()), 10, CV_64F);
    for (size_t i = 0; i < v.size(); ++i) {
      const int r = static_cast<int>(i);
      if (v[i].features.type() != CV_32FC1 || v[i].features.cols != n) {
        throw Error("pose samples: features of different lengths in one set");
      }
      v[i].features.copyTo(x.row(r));
      const cv::Vec3d& o = v[i].window_offset_m;
      const double m[10] = {v[i].angles_deg[0],
                            v[i].angles_deg[1],
                            v[i].angles_deg[2],
                            v[i].depth_m,
                            v[i].measured_share,
                            double(v[i].identity),
                            o[0],
                            o[1],
                            o[2],
                            v[i].jittered ? 1.0 : 0.0};
      for (int j = 0; j < 10; ++j) meta.at<double>(r, j) = m[j];
    }
    fs << ("features_" + std::to_string(s)) << x << ("meta_" + std::to_string(s)) << meta;
  }
  fs.release();
}

std::vector<std::vector<PoseSample>> read_pose_samples(const std::filesystem::path& path) {
  const auto bad = [&](const std::string& what) { return FileError(path, what); };
  std::vector<std::vector<PoseSample>> out;
  try {
    cv::FileStorage fs(path.string(), cv::FileStorage::READ);
    if (!fs.isOpened()) throw bad("cannot be opened as pose samples (OpenCV YAML)");
    std::string format;
    fs["format"] >> format;
    int version = 0, sets = 0;
    fs["version"] >> version;
    fs["sets"] >> sets;
    if (format != kSamplesFormat || version < 1 || version > kSamplesVersion) {
      throw bad("format '" + format + "' version " + std::to_string(version) + ": expected '" +
                kSamplesFormat + "' version " + std::to_string(kSamplesVersion));
    }
    if (sets < 1 || sets > 16) throw bad("'sets' must be 1..16");
    for (int s = 0; s < sets; ++s) {
      cv::Mat x, meta;
      fs["features_" + std::to_string(s)] >> x;
      fs["meta_" + std::to_string(s)] >> meta;
      if (fs["meta_" + std::to_string(s)].empty()) throw bad("has no set " + std::to_string(s));
      if (x.empty() && meta.empty()) {  // an empty set
        out.emplace_back();
        continue;
      }
      const int meta_cols = version >= 3 ? 10 : version >= 2 ? 9 : 6;
      if (x.type() != CV_32FC1 || meta.type() != CV_64FC1 || meta.cols != meta_cols ||
          meta.rows != x.rows || !cv::checkRange(x) || !cv::checkRange(meta)) {
        throw bad("set " + std::to_string(s) +
                  ": features and meta must be finite n x k float and n x " +
                  std::to_string(meta_cols) + " double matrices");
      }
      std::vector<PoseSample> v(static_cast<size_t>(x.rows));
      for (int r = 0; r < x.rows; ++r) {
        PoseSample& p = v[static_cast<size_t>(r)];
        p.features = x.row(r).clone();
        p.angles_deg = {meta.at<double>(r, 0), meta.at<double>(r, 1), meta.at<double>(r, 2)};
        p.depth_m = meta.at<double>(r, 3);
        p.measured_share = meta.at<double>(r, 4);
        p.identity = static_cast<int>(meta.at<double>(r, 5));
        if (meta_cols >= 9) {
          p.window_offset_m = {meta.at<double>(r, 6), meta.at<double>(r, 7), meta.at<double>(r, 8)};
        }
        if (meta_cols >= 10) {
          const double j = meta.at<double>(r, 9);
          if (j != 0.0 && j != 1.0) {
            throw bad("set " + std::to_string(s) + ": the jittered column (meta 9) must be 0 or 1");
          }
          p.jittered = j == 1.0;
        }
      }
      out.push_back(std::move(v));
    }
  } catch (const cv::Exception& e) {
    throw bad(std::string("is not a valid pose sample file: ") + e.what());
  }
  return out;
}

std::vector<PoseErrorRow> pose_error_table(const PoseModel& model,
                                           const std::vector<PoseSample>& samples) {
  std::vector<PoseEstimate> est;
  est.reserve(samples.size());
  for (const PoseSample& s : samples) {
    est.push_back(model.predict(s.features, s.depth_m, s.measured_share));
  }
  return pose_error_table(samples, est);
}

std::vector<PoseErrorRow> pose_error_table(const std::vector<PoseSample>& samples,
                                           const std::vector<PoseEstimate>& est) {
  if (est.size() != samples.size()) {
    throw Error("pose error table: " + std::to_string(est.size()) + " estimates for " +
                std::to_string(samples.size()) + " samples");
  }
  struct Group {
    std::string name;
    std::function<bool(const PoseSample&, const PoseEstimate&)> in;
  };
  const auto depth_in = [](double a, double b) {
    return [a, b](const PoseSample& s, const PoseEstimate&) {
      return s.depth_m >= a && s.depth_m < b;
    };
  };
  const auto yaw_in = [](double a, double b) {
    return [a, b](const PoseSample& s, const PoseEstimate&) {
      return std::abs(s.angles_deg[0]) >= a && std::abs(s.angles_deg[0]) < b;
    };
  };
  const std::vector<Group> groups = {
      {"all", [](const PoseSample&, const PoseEstimate&) { return true; }},
      {"1 m (0.7-1.5)", depth_in(0.0, 1.5)},
      {"2 m (1.5-2.5)", depth_in(1.5, 2.5)},
      {"3 m (2.5-3.5)", depth_in(2.5, 3.5)},
      {"4 m (3.5-4.5)", depth_in(3.5, 100.0)},
      {"|yaw| 0-30", yaw_in(0, 30)},
      {"|yaw| 30-60", yaw_in(30, 60)},
      {"|yaw| 60-90", yaw_in(60, 1000)},
      {"confident (>= 0.8)",
       [](const PoseSample&, const PoseEstimate& e) { return e.min_confidence() >= 0.8; }},
  };
  std::vector<PoseErrorRow> rows;
  for (const Group& g : groups) {
    PoseErrorRow r;
    r.group = g.name;
    cv::Vec3d sum(0, 0, 0), sum2(0, 0, 0), within(0, 0, 0);
    double both = 0.0, conf = 0.0;
    for (size_t i = 0; i < samples.size(); ++i) {
      if (!g.in(samples[i], est[i])) continue;
      ++r.n;
      for (int a = 0; a < 3; ++a) {
        const double e = std::abs(est[i].angles_deg[a] - samples[i].angles_deg[a]);
        sum[a] += e;
        sum2[a] += e * e;
        within[a] += e < kPoseWithinDeg ? 1.0 : 0.0;
      }
      both += (std::abs(est[i].angles_deg[0] - samples[i].angles_deg[0]) < kPoseWithinDeg &&
               std::abs(est[i].angles_deg[1] - samples[i].angles_deg[1]) < kPoseWithinDeg)
                  ? 1.0
                  : 0.0;
      conf += est[i].min_confidence();
    }
    if (r.n > 0) {
      for (int a = 0; a < 3; ++a) {
        r.mean_abs_deg[a] = sum[a] / r.n;
        r.sd_abs_deg[a] =
            std::sqrt(std::max(0.0, sum2[a] / r.n - r.mean_abs_deg[a] * r.mean_abs_deg[a]));
        r.within_deg[a] = within[a] / r.n;
      }
      r.pose_within = both / r.n;
      r.mean_confidence = conf / r.n;
    }
    rows.push_back(r);
  }
  return rows;
}

std::string format_pose_error_table(const std::vector<PoseErrorRow>& rows) {
  std::string out;
  char line[256];
  std::snprintf(line, sizeof line, "%-20s %5s  %-11s %-11s %-11s  %-17s %6s %5s\n", "group", "n",
                "yaw m/sd", "pitch m/sd", "roll m/sd", "<10deg y/p/r", "y&p<10", "conf");
  out += line;
  for (const PoseErrorRow& r : rows) {
    std::snprintf(line, sizeof line,
                  "%-20s %5d  %4.1f/%-6.1f %4.1f/%-6.1f %4.1f/%-6.1f  %4.0f%% %4.0f%% %4.0f%% "
                  "%5.0f%% %5.2f\n",
                  r.group.c_str(), r.n, r.mean_abs_deg[0], r.sd_abs_deg[0], r.mean_abs_deg[1],
                  r.sd_abs_deg[1], r.mean_abs_deg[2], r.sd_abs_deg[2], 100 * r.within_deg[0],
                  100 * r.within_deg[1], 100 * r.within_deg[2], 100 * r.pose_within,
                  r.mean_confidence);
    out += line;
  }
  return out;
}

PoseViewScores score_pose_views(const PoseModel& model, const HeadLibrary& heads,
                                const SyntheticTextures& textures, PoseDataOptions data,
                                const std::function<void(const std::string&)>& progress,
                                std::vector<PoseEstimatorOptions> variants) {
  data.mirror = false;
  data.jitter_copies = 0;
  data.test_shift_m = 0.0;
  PoseViewScores out;
  PoseEstimatorOptions first_options, aligned_options;
  first_options.min_measured_share = 0.0;
  first_options.align = false;
  first_options.mirror_average = false;  // the first window as it is (the aligned: the default)
  aligned_options.min_measured_share = 0.0;
  for (PoseEstimatorOptions& o : variants) o.min_measured_share = 0.0;
  out.variant_estimates.resize(variants.size());
  const auto on_view = [&](const PoseView& v, const cv::Mat& measured) {
    ++out.rendered;
    const PoseCamera cam = PoseCamera::from_rig(v.scene.rig);
    const PoseEstimator first(model, cam, first_options), aligned(model, cam, aligned_options);
    const auto a = first.estimate(measured, {}, v.scene.left, v.center_given);
    if (!a) return;
    const auto b = aligned.estimate(measured, {}, v.scene.left, v.center_given);
    PoseSample s;
    s.angles_deg = v.angles_deg;
    s.depth_m = a->depth_m;
    s.measured_share = a->measured_share;
    s.window_offset_m = v.center_given - v.center_true;
    out.views.push_back(s);
    out.first.push_back(*a);
    out.aligned.push_back(b ? *b : *a);
    for (size_t i = 0; i < variants.size(); ++i) {
      const auto c = PoseEstimator(model, cam, variants[i])
                         .estimate(measured, {}, v.scene.left, v.center_given);
      out.variant_estimates[i].push_back(c ? *c : *a);
    }
  };
  make_pose_data(heads, textures, data, {model.feature_options()}, progress, on_view);
  return out;
}

}  // namespace headloc
