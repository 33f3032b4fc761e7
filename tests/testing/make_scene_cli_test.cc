// The head mesh options end to end, through the built programs: monitor-make-scene renders a
// non-ICT mesh (written here) into a folder whose truth reads back and whose pair shows the head
// where the truth says (SAD depth at the head centre); `headloc locate` finds the head in the
// folder as written; bad input is refused naming it; monitor-make-sequence --head-mesh and
// pose_eval --head-mesh (when the benchmarks are built) use the mesh.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>

#include "../common/command.h"
#include "../common/egg_head.h"
#include "headloc/core/image_io.h"
#include "headloc/core/pfm.h"
#include "headloc/head/locate_pipeline.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/scene_folder.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
const std::string kBin = std::string(HEADLOC_BINARY_DIR) + "/bin/";
const std::string kSrc = HEADLOC_SOURCE_DIR;
constexpr double kFoundM = 0.10;  // a head is found within 10 cm of the truth (head_truth.h)
// The face's surface lies 5-12 cm in front of the skull's centre; the SAD depth at 2 m is good
// to a few centimetres.
constexpr double kSurfaceMinM = 0.02, kSurfaceMaxM = 0.16;

struct Dir {
  fs::path path;
  Dir() {
    path = fs::temp_directory_path() / ("headloc_make_scene_" + std::to_string(::getpid()));
    fs::remove_all(path);
    fs::create_directories(path);
    test::write_egg_head(path / "egg.obj");
    test::write_egg_head(path / "egg_plain.obj", false);
    cv::Mat green(64, 64, CV_8UC3, cv::Scalar(40, 200, 40));
    save_image(path / "green.png", green);
  }
  ~Dir() { fs::remove_all(path); }
  std::string operator/(const std::string& f) const { return (path / f).string(); }
};
const Dir& dir() {
  static const Dir d;
  return d;
}

std::string egg_args(bool texture) {
  return " --head-mesh " + dir() / "egg.obj" + " --head-height-m 0.23" +
         (texture ? " --head-texture " + dir() / "green.png" : "");
}

test::CommandResult make_scene(const std::string& out, const std::string& args) {
  return test::run_shell(kBin + "monitor-make-scene --out " + dir() / out + " " + args);
}

// The median measured SAD disparity in a 5 x 5 window at the head centre's pixel, as a depth.
double sad_depth_at_head(const std::string& folder, const SceneHeadTruth& h, const SceneTruth& t) {
  const cv::Mat left = load_image(dir() / folder + "/left.png", ImageMode::kColor);
  const cv::Mat right = load_image(dir() / folder + "/right.png", ImageMode::kColor);
  DisparityOptions o = LocatePipelineOptions::workcell_defaults().disparity;
  o.max_disparity = 64;
  DisparityEngine engine(o);
  const DisparityResult& r = engine.compute(left, right);
  const double cx = (t.image_size.width - 1) / 2.0, cy = (t.image_size.height - 1) / 2.0;
  const int u = static_cast<int>(std::lround(cx + t.focal_px * h.center_left[0] / h.depth_m));
  const int v = static_cast<int>(std::lround(cy + t.focal_px * h.center_left[1] / h.depth_m));
  std::vector<float> d;
  for (int dv = -2; dv <= 2; ++dv) {
    for (int du = -2; du <= 2; ++du) {
      if (r.valid.at<uchar>(v + dv, u + du)) d.push_back(r.disparity.at<float>(v + dv, u + du));
    }
  }
  if (d.empty()) return 0.0;
  std::nth_element(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(d.size() / 2), d.end());
  return t.focal_px * t.baseline_m / static_cast<double>(d[d.size() / 2]);
}

TEST(MakeScene, RendersANonIctMeshWhereTheTruthSays) {
  const auto r = make_scene("egg", "--distance-m 2 --lateral-m 0.3 --yaw-deg 25" + egg_args(true));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("rendered in"), std::string::npos) << r.output;
  const SceneTruth t = read_scene_truth(dir() / "egg/truth.json");
  ASSERT_EQ(t.heads.size(), 1u);
  const SceneHeadTruth& h = t.heads[0];
  EXPECT_EQ(t.head_mesh, dir() / "egg.obj");
  EXPECT_EQ(t.head_texture, dir() / "green.png");
  EXPECT_NEAR(h.depth_m, 2.0, 1e-3);
  EXPECT_NEAR(h.center_left[0], 0.3, 1e-3);
  EXPECT_NEAR(h.pose_deg[0], 25.0, 0.02);
  EXPECT_TRUE(h.in_image);
  EXPECT_GT(h.visible_fraction, 0.9);
  // The pair shows a surface just in front of the head centre (stereo, not the truth map).
  const double z = sad_depth_at_head("egg", h, t);
  EXPECT_GT(h.depth_m - z, kSurfaceMinM) << z;
  EXPECT_LT(h.depth_m - z, kSurfaceMaxM) << z;
  const cv::Mat truth_d = read_pfm(dir() / "egg/disparity.pfm");
  const double cx = (t.image_size.width - 1) / 2.0, cy = (t.image_size.height - 1) / 2.0;
  const cv::Point c(static_cast<int>(std::lround(cx + t.focal_px * h.center_left[0] / h.depth_m)),
                    static_cast<int>(std::lround(cy + t.focal_px * h.center_left[1] / h.depth_m)));
  const double z_true = t.focal_px * t.baseline_m / static_cast<double>(truth_d.at<float>(c));
  EXPECT_GT(h.depth_m - z_true, kSurfaceMinM);
  EXPECT_LT(h.depth_m - z_true, kSurfaceMaxM);
  // The head wears the texture: green at its centre (a skin tone is red over green over blue).
  const cv::Mat left = load_image(dir() / "egg/left.png", ImageMode::kColor);
  const cv::Scalar m = cv::mean(left(cv::Rect(c.x - 2, c.y - 2, 5, 5)));
  EXPECT_GT(m[1], m[2] + 40) << m;
  EXPECT_GT(m[1], m[0] + 40) << m;
  // truth.csv: head_eval's columns, the same centre.
  std::ifstream csv(dir() / "egg/truth.csv");
  std::string header, row;
  std::getline(csv, header);
  std::getline(csv, row);
  EXPECT_EQ(header, "person,x,y,z,box_left,box_top,box_width,box_height,visible_fraction");
  std::vector<double> fields;
  std::stringstream cells(row);
  for (std::string cell; std::getline(cells, cell, ',');) fields.push_back(std::stod(cell));
  ASSERT_EQ(fields.size(), 9u) << row;
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(fields[1 + k], h.center_left[k], 1e-5) << row;
  EXPECT_EQ(fields[5], h.box_left.y) << row;
}

// `headloc locate` on the folder as written, with the default ICT FaceKit head and the egg.
TEST(MakeScene, HeadlocLocateFindsTheHeadInTheFolder) {
  for (const std::string& head : {std::string("ict"), std::string("egg_plain")}) {
    const std::string mesh =
        head == "ict" ? "" : " --head-mesh " + dir() / "egg_plain.obj" + " --head-height-m 0.23";
    const auto r = make_scene("locate_" + head, "--distance-m 2 --camera-pitch-deg 15" + mesh);
    ASSERT_EQ(r.status, 0) << r.output;
    const std::string f = dir() / ("locate_" + head);
    std::string locate = kBin;
    for (const std::string& part :
         {std::string("headloc locate --rig "), f, std::string("/rig.yml --skin-model "), kSrc,
          std::string("/models/skin_default.yml --left "), f, std::string("/left.png --right "), f,
          std::string("/right.png --json "), f, std::string("/heads.json")}) {
      locate += part;
    }
    const auto l = test::run_shell(locate);
    ASSERT_EQ(l.status, 0) << l.output;
    const SceneTruth t = read_scene_truth(f + "/truth.json");
    const nlohmann::json j = nlohmann::json::parse(test::read_text(f + "/heads.json"));
    double best = 1e9;
    for (const auto& h : j.at("heads")) {
      const cv::Vec3d c(h["center"][0], h["center"][1], h["center"][2]);
      best = std::min(best, cv::norm(c - t.heads.at(0).center_left));
    }
    EXPECT_LT(best, kFoundM) << head << "\n" << j.dump();
  }
}

// (The mesh checks and option ranges in full: scene_folder_test; here what the program adds.)
TEST(MakeScene, BadInputIsRefusedNamingIt) {
  const std::pair<std::string, std::string> bad[] = {
      {" --head-mesh " + dir() / "none.obj", "none.obj: cannot open"},
      {" --head-mesh " + dir() / "egg_plain.obj --head-height-m 0.23 --head-texture " +
           dir() / "green.png",
       "has no texture coordinates"},
      {egg_args(false) + " --mesh-unit-m 0", "--mesh-unit-m = 0"},
      {" --head-texture " + dir() / "green.png", "--head-texture needs --head-mesh"},
      {" --distance-m abc", "'--distance-m' is invalid"},
      {" --distance-m 0.1", "--distance-m = 0.1000: expected 0.4..20"},
      {" --size 640x", "--size '640x': expected WIDTHxHEIGHT"},
      {" --posture flying", "--posture = 'flying'"},
  };
  for (const auto& [args, expected] : bad) {
    const auto r = make_scene("never", args);
    EXPECT_EQ(r.status, 1) << args << "\n" << r.output;
    EXPECT_NE(r.output.find(expected), std::string::npos) << args << "\n" << r.output;
    EXPECT_FALSE(fs::exists(dir() / "never")) << args;
  }
  fs::create_directories(dir() / "taken");
  EXPECT_NE(make_scene("taken", "").output.find("exists: give a new folder"), std::string::npos);
  const auto help = test::run_shell(kBin + "monitor-make-scene --help");
  EXPECT_EQ(help.status, 0);
  for (const char* o :
       {"--head-mesh", "--head-texture", "--mesh-unit-m", "--head-height-m", "--camera-height-m",
        "--camera-pitch-deg", "--focal-px", "--baseline-m", "--size", "--distance-m", "--lateral-m",
        "--yaw-deg", "--pitch-deg", "--roll-deg", "--posture", "--seed", "exit status:"}) {
    EXPECT_NE(help.output.find(o), std::string::npos) << o;
  }
}

// Every person of the family wears the mesh: the frames change, and the texture shows.
TEST(MakeSequence, HeadMeshIsWornByThePeople) {
  const std::string base = kBin + "monitor-make-sequence --family walkin --seconds 1 --size " +
                           "160x120 --seed 3 --out ";
  const auto plain = test::run_shell(base + dir() / "seq_ict");
  ASSERT_EQ(plain.status, 0) << plain.output;
  const auto worn = test::run_shell(base + dir() / "seq_egg" + egg_args(true));
  ASSERT_EQ(worn.status, 0) << worn.output;
  int differing = 0, green = 0;
  for (const char* frame : {"0000", "0010", "0020"}) {
    const std::string name = std::string("/frames/") + frame + "_left.png";
    const cv::Mat a = load_image(dir() / "seq_ict" + name, ImageMode::kColor);
    const cv::Mat b = load_image(dir() / "seq_egg" + name, ImageMode::kColor);
    cv::Mat diff;
    cv::absdiff(a, b, diff);
    cv::Mat grey;
    cv::cvtColor(diff, grey, cv::COLOR_BGR2GRAY);
    differing += cv::countNonZero(grey > 30);
    for (int v = 0; v < b.rows; ++v) {
      for (int u = 0; u < b.cols; ++u) {
        const cv::Vec3b& p = b.at<cv::Vec3b>(v, u);
        green += p[1] > p[0] + 60 && p[1] > p[2] + 60 ? 1 : 0;
      }
    }
  }
  EXPECT_GT(differing, 30);
  EXPECT_GT(green, 20);
  const auto both = test::run_shell(base + dir() / "seq_both --ellipsoid-heads" + egg_args(false));
  EXPECT_EQ(both.status, 1);
  EXPECT_NE(both.output.find("--head-mesh and --ellipsoid-heads"), std::string::npos);
}

TEST(PoseEval, HeadMeshScoresTheShippedModelOnThatMesh) {
  if (!fs::exists(kBin + "pose_eval")) GTEST_SKIP() << "pose_eval is built with the benchmarks";
  const auto r = test::run_shell("cd " + kSrc + " && " + kBin +
                                 "pose_eval --eval-people 1 --views 3" + egg_args(false));
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("pose_eval --head-mesh " + dir() / "egg.obj" + ": 3 views of 1"),
            std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("models/pose_default.yml.gz (headloc-train-pose"), std::string::npos);
  const size_t all = r.output.find("\nall ");
  ASSERT_NE(all, std::string::npos) << r.output;
  const int n = std::stoi(r.output.substr(all + 5, 22));
  EXPECT_GE(n, 1);
  EXPECT_LE(n, 3);
  const auto cache = test::run_shell(kBin + "pose_eval --cache x.yml.gz" + egg_args(false));
  EXPECT_EQ(cache.status, 1);
  EXPECT_NE(cache.output.find("--cache does not apply with --head-mesh"), std::string::npos);
}

}  // namespace
}  // namespace headloc
