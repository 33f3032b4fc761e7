// One scene to a folder (scene_folder.h): the person placed where asked with the pose asked, the
// pose convention of DESIGN.md on a rendered mesh, a non-ICT mesh worn (and its checks), the
// folder and its truth.json read back, malformed truth files rejected.
#include "headloc/testing/scene_folder.h"

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>

#include "../common/egg_head.h"
#include "../common/rendered_scenes.h"
#include "../common/temp_dir.h"
#include "headloc/core/error.h"
#include "headloc/core/pfm.h"
#include "headloc/core/rig.h"

namespace headloc {
namespace {

using testing_scenes::workcell_textures;

namespace fs = std::filesystem;
const fs::path kData = fs::path(HEADLOC_SOURCE_DIR) / "data";
constexpr double kPlaceTolM = 1e-3;   // single_scene_options' promise
constexpr double kPoseTolDeg = 0.02;  // 0.01 promised, printed values rounded
constexpr double kNoseShiftPx = 3.0;  // the nose's image offset at 1.2 m, 40 deg of yaw

fs::path temp_dir() {
  static const fs::path d = test::process_temp_dir("headloc_scene_folder_test");
  return d;
}

std::shared_ptr<const HeadMesh> egg() {
  static const std::shared_ptr<const HeadMesh> m = [] {
    const fs::path p = temp_dir() / "egg.obj";
    test::write_egg_head(p);
    HeadMeshLoadOptions lo;
    lo.head_height_m = test::kEggHeadHeightM;
    return load_worn_head_mesh(p, lo);
  }();
  return m;
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(SceneFolder, PlacesTheHeadWhereAskedWithThePoseAsked) {
  struct Case {
    SyntheticPose posture;
    double distance, lateral, yaw, pitch, roll, camera_pitch, camera_height;
  };
  const Case cases[] = {{SyntheticPose::kStanding, 2.0, 0.0, 0, 0, 0, 20, 2.4},
                        {SyntheticPose::kClassic, 1.2, -0.4, -50, 20, -10, 20, 2.4},
                        {SyntheticPose::kBending, 3.0, 0.3, 30, -15, 5, 10, 1.6},
                        {SyntheticPose::kSitting, 2.5, 0.0, 120, 0, 0, 40, 3.0}};
  for (const Case& c : cases) {
    SingleSceneOptions o;
    o.image_size = {64, 48};  // the truth does not depend on the size
    o.focal_px = 60;
    o.posture = c.posture;
    o.distance_m = c.distance;
    o.lateral_m = c.lateral;
    o.yaw_deg = c.yaw;
    o.pitch_deg = c.pitch;
    o.roll_deg = c.roll;
    o.camera_pitch_deg = c.camera_pitch;
    o.camera_height_m = c.camera_height;
    const SyntheticSceneOptions s = single_scene_options(o, egg(), workcell_textures());
    const SyntheticScene scene = render_scene(s, workcell_textures());
    const SceneTruth t = scene_truth(scene, s, workcell_textures());
    ASSERT_EQ(t.heads.size(), 1u);
    const SceneHeadTruth& h = t.heads[0];
    EXPECT_NEAR(h.center_left[0], c.lateral, kPlaceTolM) << to_string(c.posture);
    EXPECT_NEAR(h.center_left[2], c.distance, kPlaceTolM) << to_string(c.posture);
    EXPECT_NEAR(h.depth_m, c.distance, kPlaceTolM);
    EXPECT_NEAR(h.range_m, cv::norm(h.center_left), 1e-9);
    EXPECT_NEAR(h.pose_deg[0], c.yaw, kPoseTolDeg) << to_string(c.posture);
    EXPECT_NEAR(h.pose_deg[1], c.pitch, kPoseTolDeg) << to_string(c.posture);
    EXPECT_NEAR(h.pose_deg[2], c.roll, kPoseTolDeg) << to_string(c.posture);
    EXPECT_EQ(h.posture, to_string(c.posture));
  }
}

// A red mark on the egg's nose (its texture) moves to the image's right for a positive yaw and up
// for a positive pitch, as DESIGN.md signs the angles.
TEST(SceneFolder, PoseFollowsTheDesignConvention) {
  HeadMesh marked = *egg();
  marked.texture = cv::Mat(64, 64, CV_8UC3, cv::Scalar(90, 150, 90));
  // The nose: longitude 0 (u 0.5), latitude -0.08 (v 0.47; the image row is 1 - v).
  cv::circle(marked.texture, {32, 34}, 3, cv::Scalar(0, 0, 255), cv::FILLED);
  const auto mesh = std::make_shared<const HeadMesh>(marked);
  const auto nose_offset = [&](double yaw, double pitch) {
    SingleSceneOptions o;
    o.image_size = {320, 240};
    o.focal_px = 300;
    o.distance_m = 1.2;
    o.camera_pitch_deg = 10;
    o.camera_height_m = 1.8;
    o.yaw_deg = yaw;
    o.pitch_deg = pitch;
    const SyntheticSceneOptions s = single_scene_options(o, mesh, workcell_textures());
    const SyntheticScene scene = render_scene(s, workcell_textures());
    cv::Point2d sum(0, 0);
    int n = 0;
    for (int v = 0; v < scene.left.rows; ++v) {
      for (int u = 0; u < scene.left.cols; ++u) {
        const cv::Vec3b& p = scene.left.at<cv::Vec3b>(v, u);
        if (scene.labels.at<std::uint16_t>(v, u) == make_label(SyntheticLabel::kHead, 0) &&
            p[2] > p[1] + 60) {
          sum += cv::Point2d(u, v), ++n;
        }
      }
    }
    EXPECT_GT(n, 3) << yaw << " " << pitch;
    const cv::Vec3d c = scene.heads.at(0).center_left;
    return sum / std::max(1, n) -
           cv::Point2d((s.image_size.width - 1) / 2.0 + s.focal_px * c[0] / c[2],
                       (s.image_size.height - 1) / 2.0 + s.focal_px * c[1] / c[2]);
  };
  const cv::Point2d front = nose_offset(0, 0);
  EXPECT_LT(std::abs(front.x), 2.0) << front;  // the mark straight ahead, to a texel
  EXPECT_GT(nose_offset(40, 0).x, kNoseShiftPx);
  EXPECT_LT(nose_offset(-40, 0).x, -kNoseShiftPx);
  EXPECT_LT(nose_offset(0, 30).y - front.y, -kNoseShiftPx);
  EXPECT_GT(nose_offset(0, -30).y - front.y, kNoseShiftPx);
}

TEST(SceneFolder, RejectsWhatCannotBeRenderedNamingTheOption) {
  SingleSceneOptions o;
  o.distance_m = 0.1;
  EXPECT_NE(error_of([&] { o.validate(); }).find("--distance-m = 0.1000: expected 0.4..20"),
            std::string::npos);
  o = {};
  o.yaw_deg = std::nan("");
  EXPECT_NE(error_of([&] { o.validate(); }).find("--yaw-deg"), std::string::npos);
  o = {};
  o.body_yaw_deg = 0;
  o.yaw_deg = 150;  // the head 150 deg from the body
  EXPECT_NE(
      error_of([&] { single_scene_options(o, egg(), workcell_textures()); }).find("would turn"),
      std::string::npos);
  o = {};
  o.camera_pitch_deg = 70;
  o.camera_height_m = 4;
  o.distance_m = 0.5;  // straight below the camera: the feet behind its foot
  EXPECT_NE(error_of([&] { single_scene_options(o, egg(), workcell_textures()); }).find("feet"),
            std::string::npos);
  EXPECT_NE(error_of([] {
              parse_synthetic_pose("flying", "--posture");
            }).find("--posture = 'flying': expected one of classic, standing"),
            std::string::npos);
  EXPECT_EQ(parse_synthetic_pose("reaching-up", "--posture"), SyntheticPose::kReachingUp);
  EXPECT_EQ(parse_synthetic_headwear("hard-hat", "--headwear"), SyntheticHeadwear::kHardHat);
  EXPECT_NE(error_of([] { parse_synthetic_headwear("helmet", "--headwear"); }).find("helmet"),
            std::string::npos);
}

TEST(SceneFolder, WornMeshesAreChecked) {
  const fs::path d = temp_dir();
  test::write_egg_head(d / "egg_plain.obj", false);
  HeadMeshLoadOptions lo;
  lo.head_height_m = test::kEggHeadHeightM;
  lo.unit_m = 1.0;  // a centimetre mesh read as metres
  std::string e = error_of([&] { load_worn_head_mesh(d / "egg_plain.obj", lo); });
  EXPECT_NE(e.find("23.0000 m high"), std::string::npos) << e;
  EXPECT_NE(e.find("a unit of about 0.0108"), std::string::npos) << e;
  lo.unit_m = 0.01;
  EXPECT_EQ(load_worn_head_mesh(d / "egg_plain.obj", lo)->uv.size(), 0u);
  lo.texture = kData / "faces/textures/aloe.jpg";
  e = error_of([&] { load_worn_head_mesh(d / "egg_plain.obj", lo); });
  EXPECT_NE(e.find("has no texture coordinates"), std::string::npos) << e;
  lo.texture = d / "no_such_texture.png";
  e = error_of([&] { load_worn_head_mesh(d / "egg_plain.obj", lo); });
  EXPECT_NE(e.find("no_such_texture.png: the head texture does not exist"), std::string::npos) << e;
  lo.texture.clear();
  e = error_of([&] { load_worn_head_mesh(d / "no_such_mesh.obj", lo); });
  EXPECT_NE(e.find("no_such_mesh.obj: cannot open"), std::string::npos) << e;
  std::ofstream(d / "bad_index.obj") << "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n";
  e = error_of([&] { load_worn_head_mesh(d / "bad_index.obj", lo); });
  EXPECT_NE(e.find("uses vertex 9 but the file has 3 vertices"), std::string::npos) << e;
  std::ofstream(d / "text.obj") << "this is not\na mesh\n";
  e = error_of([&] { load_worn_head_mesh(d / "text.obj", lo); });
  EXPECT_NE(e.find("no triangle"), std::string::npos) << e;
}

TEST(SceneFolder, ASingleHeadLibraryMixesToItsMesh) {
  const HeadLibrary lib = single_head_library(egg());
  const HeadMesh mixed = mix_head_meshes(*lib.neutral, {lib.identities[0].get()}, {0.9});
  ASSERT_EQ(mixed.vertices.size(), egg()->vertices.size());
  for (size_t i = 0; i < mixed.vertices.size(); ++i) {
    EXPECT_LT(cv::norm(mixed.vertices[i] - egg()->vertices[i]), 1e-6) << i;
  }
  EXPECT_EQ(mixed.uv, egg()->uv);
}

TEST(SceneFolder, WritesTheFolderAndReadsTheTruthBack) {
  SingleSceneOptions o;
  o.image_size = {160, 120};
  o.focal_px = 150;
  o.yaw_deg = 20;
  const SyntheticSceneOptions s = single_scene_options(o, egg(), workcell_textures());
  const SyntheticScene scene = render_single_scene(o, s, workcell_textures());
  SceneTruth t = scene_truth(scene, s, workcell_textures());
  t.head_mesh = "egg.obj";
  const fs::path dir = temp_dir() / "folder";
  fs::remove_all(dir);
  write_scene_folder(dir, scene, t);
  for (const char* f : {"left.png", "right.png", "rig.yml", "disparity.pfm", "truth.csv"}) {
    EXPECT_TRUE(fs::is_regular_file(dir / f)) << f;
  }
  const Rig rig = read_rig(dir / "rig.yml");
  EXPECT_EQ(rig.image_size, cv::Size(160, 120));
  EXPECT_TRUE(rig.floor_plane.has_value());
  const cv::Mat d = read_pfm(dir / "disparity.pfm");
  ASSERT_EQ(d.size(), scene.disparity.size());
  EXPECT_EQ(cv::norm(d, scene.disparity, cv::NORM_INF), 0.0);
  const SceneTruth back = read_scene_truth(dir / "truth.json");
  EXPECT_EQ(back.image_size, t.image_size);
  EXPECT_EQ(back.head_mesh, "egg.obj");
  EXPECT_EQ(back.seed, t.seed);
  EXPECT_DOUBLE_EQ(back.focal_px, t.focal_px);
  ASSERT_EQ(back.heads.size(), 1u);
  EXPECT_LT(cv::norm(back.heads[0].center_left - t.heads[0].center_left), 1e-12);
  EXPECT_LT(cv::norm(back.heads[0].pose_deg - t.heads[0].pose_deg), 1e-12);
  EXPECT_EQ(back.heads[0].box_left, t.heads[0].box_left);
  EXPECT_EQ(back.heads[0].visible_pixels, t.heads[0].visible_pixels);
  EXPECT_EQ(back.heads[0].in_image, t.heads[0].in_image);
  EXPECT_NE(error_of([&] { write_scene_folder(dir, scene, t); }).find("exists"), std::string::npos);
}

TEST(SceneFolder, MalformedTruthFilesAreRejectedNamingTheFile) {
  const fs::path d = temp_dir();
  SceneTruth t;
  t.heads.resize(1);
  write_scene_truth(d / "good.json", t);
  std::ifstream in(d / "good.json");
  const std::string good((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  ASSERT_EQ(read_scene_truth(d / "good.json").heads.size(), 1u);
  const auto replaced = [&](const std::string& from, const std::string& to) {
    std::string s = good;
    const size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    return s.replace(at, from.size(), to);
  };
  const std::pair<std::string, std::string> bad[] = {
      {"{ not json", "is not a valid scene truth file"},
      {replaced("headloc-scene-truth", "headloc-other"), "format 'headloc-other'"},
      {replaced("\"version\": 1", "\"version\": 2"), "version 2"},
      {replaced("\"depth_m\"", "\"depth\""), "depth_m"},
      {replaced("\"in_image\": false", "\"in_image\": 3"), "is not a valid scene truth file"},
  };
  for (const auto& [text, expected] : bad) {
    std::ofstream(d / "bad.json") << text;
    const std::string e = error_of([&] { read_scene_truth(d / "bad.json"); });
    EXPECT_NE(e.find((d / "bad.json").string()), std::string::npos) << e;
    EXPECT_NE(e.find(expected), std::string::npos) << e;
  }
  EXPECT_NE(error_of([&] { read_scene_truth(d / "missing.json"); }).find("cannot open"),
            std::string::npos);
}

}  // namespace
}  // namespace headloc
