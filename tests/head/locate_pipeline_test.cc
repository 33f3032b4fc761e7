#include "headloc/head/locate_pipeline.h"

#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"
#include "headloc/skin/skin_training.h"
#include "headloc/testing/head_truth.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {
namespace {

namespace fs = std::filesystem;
const fs::path kRoot(HEADLOC_SOURCE_DIR);
const fs::path kHeadloc = fs::path(HEADLOC_BINARY_DIR) / "bin/headloc";

// A scene, its files and a skin model trained on data/skin, shared by the tests.
struct Fixture {
  fs::path dir;
  SyntheticScene scene;
  SkinModel model;
  Fixture() {
    dir = fs::temp_directory_path() / ("headloc_locate_test_" + std::to_string(::getpid()));
    fs::create_directories(dir);
    const SyntheticTextures tex = load_synthetic_textures(kRoot / "data/faces");
    SyntheticSceneOptions o;
    SyntheticPerson a, b;
    a.floor_xy_m = {0.4, 2.4};
    a.face_index = 3;
    b.floor_xy_m = {-0.9, 3.6};
    b.face_index = 14;
    b.yaw_rad = 0.6;
    b.sitting = true;
    b.height_m = 1.3;
    o.people = {a, b};
    SyntheticPoster p;
    p.floor_xy_m = {1.4, 4.0};
    p.bottom_m = 1.3;
    p.width_m = 0.3;
    p.height_m = 0.39;
    o.posters = {p};
    scene = render_scene(o, tex);
    save_image(dir / "left.png", scene.left);
    save_image(dir / "right.png", scene.right);
    write_rig(scene.rig, dir / "rig.yml");
    Rig other = make_rectified_rig({320, 240}, 240, {159.5, 119.5}, 0.12);
    write_rig(other, dir / "rig_320.yml");
    SkinTrainingInput input;
    input.pairs = pair_skin_photos({kRoot / "data/skin/pratheepan/FacePhoto"},
                                   {kRoot / "data/skin/pratheepan/GroundT_FacePhoto"})
                      .pairs;
    SkinTrainingOptions to = default_skin_training_options();
    to.rule_gate = false;
    to.baselines = false;
    model = train_skin_model(input, to).model;
    write_skin_model(model, dir / "skin.yml");
    std::ofstream(dir / "corrupt.yml") << "%YAML:1.0\nthis: is not a skin model\n";
  }
  ~Fixture() { fs::remove_all(dir); }
};

Fixture& fixture() {
  static Fixture f;
  return f;
}

int run(const std::string& args, std::string* err = nullptr) {
  const fs::path err_file = fixture().dir / "stderr.txt";
  const std::string cmd = kHeadloc.string() + " " + args + " > /dev/null 2> " + err_file.string();
  const int rc = std::system(cmd.c_str());
  if (err) {
    std::ifstream in(err_file);
    std::stringstream ss;
    ss << in.rdbuf();
    *err = ss.str();
  }
  return rc;
}

TEST(LocatePipeline, FindsBothPeopleOnRenderedPair) {
  Fixture& f = fixture();
  LocatePipeline pipeline(f.scene.rig, f.model, LocatePipelineOptions::workcell_defaults());
  const LocateResult& r = pipeline.run(f.scene.left, f.scene.right);
  std::vector<cv::Vec3d> centers;
  std::vector<cv::Rect> boxes;
  for (const HeadDetection& h : r.heads.heads) {
    centers.push_back(h.center_left);
    boxes.push_back(h.box);
  }
  const HeadMatchResult m = match_heads(f.scene, centers, boxes);
  EXPECT_EQ(m.truth_heads, 2);
  EXPECT_EQ(m.found, 2);
  EXPECT_EQ(m.false_heads, 0);
  EXPECT_GT(r.timing.disparity_ms, 0.0);
  EXPECT_GE(r.timing.total_ms, r.timing.heads_ms);
  // The disparity engine's own breakdown comes with the stage's time, and lies within it.
  EXPECT_GT(r.timing.disparity_stages.cost_ms, 0.0);
  EXPECT_GT(r.timing.disparity_stages.total_ms, 0.0);
  EXPECT_LE(r.timing.disparity_stages.total_ms, r.timing.disparity_ms);
}

// The disparity range follows the rig (docs/head.md "Near heads beyond the disparity range").
TEST(LocatePipeline, MaxDisparityForRigCoversTheNearestHead) {
  // f B = 67.2 px m: 84 at 0.8 m, rounded up to 96.
  EXPECT_EQ(max_disparity_for_rig(make_rectified_rig({640, 480}, 560, {319.5, 239.5}, 0.12), 0.8),
            96);
  // The TEST families' ceiling rig: f B = 162 px m, 202.5 at 0.8 m -> 208 (a fixed 64 reaches
  // only 2.5 m).
  EXPECT_EQ(max_disparity_for_rig(make_rectified_rig({1280, 720}, 900, {639.5, 359.5}, 0.18), 0.8),
            208);
  EXPECT_EQ(max_disparity_for_rig(make_rectified_rig({640, 480}, 100, {319.5, 239.5}, 0.05), 0.8),
            16);  // at least 16
  EXPECT_EQ(max_disparity_for_rig(make_rectified_rig({1280, 720}, 2000, {639.5, 359.5}, 0.5), 0.8),
            256);  // at most 256
  EXPECT_EQ(max_disparity_for_rig(make_rectified_rig({160, 120}, 900, {79.5, 59.5}, 0.18), 0.8),
            144);  // below the width
  EXPECT_THROW(max_disparity_for_rig(make_rectified_rig({640, 480}, 560, {319.5, 239.5}, 0.12), 0),
               OptionError);
}

// A head 1.46 m from a rig with f B = 96 px m has a disparity of 66: beyond a fixed range of 64
// it is not measured and not found; with the range from the rig it is.
TEST(LocatePipeline, FindsAHeadNearerThanTheFixedRangeReaches) {
  const SyntheticTextures tex = load_synthetic_textures(kRoot / "data/faces");
  SyntheticSceneOptions o;
  o.baseline_m = 0.2;
  SyntheticPerson a;
  a.floor_xy_m = {0.0, 1.3};
  a.face_index = 3;
  o.people = {a};
  const SyntheticScene scene = render_scene(o, tex);
  ASSERT_EQ(scene.heads.size(), 1u);
  ASSERT_TRUE(scene.heads[0].in_image);
  const double d_true =
      scene.rig.focal_px() * scene.rig.baseline_m() / scene.heads[0].center_left[2];
  ASSERT_GT(d_true, 64.0);
  const auto found = [&](int max_disparity) {
    LocatePipelineOptions po = LocatePipelineOptions::workcell_defaults();
    po.rectify = false;
    po.disparity.max_disparity = max_disparity;
    LocatePipeline pipeline(scene.rig, fixture().model, po);
    const LocateResult& r = pipeline.run(scene.left, scene.right);
    std::vector<cv::Vec3d> centers;
    std::vector<cv::Rect> boxes;
    for (const HeadDetection& h : r.heads.heads) {
      centers.push_back(h.center_left);
      boxes.push_back(h.box);
    }
    return match_heads(scene, centers, boxes).found;
  };
  EXPECT_EQ(found(64), 0) << "true disparity " << d_true;
  const int auto_range = max_disparity_for_rig(scene.rig, 0.8);
  EXPECT_EQ(auto_range, 128);
  EXPECT_EQ(found(auto_range), 1) << "true disparity " << d_true;
}

// The JSON file reads back with the fields DESIGN.md promises.
TEST(LocatePipeline, JsonReadsBack) {
  Fixture& f = fixture();
  LocatePipeline pipeline(f.scene.rig, f.model, LocatePipelineOptions::workcell_defaults());
  const LocateResult& r = pipeline.run(f.scene.left, f.scene.right);
  const fs::path path = f.dir / "heads.json";
  write_locate_json(path, r.heads, r.timing);
  std::ifstream in(path);
  const nlohmann::json j = nlohmann::json::parse(in);
  ASSERT_EQ(j["heads"].size(), r.heads.heads.size());
  for (size_t i = 0; i < r.heads.heads.size(); ++i) {
    const HeadDetection& h = r.heads.heads[i];
    const auto& jh = j["heads"][i];
    EXPECT_EQ(jh["box"][0].get<int>(), h.box.x);
    EXPECT_EQ(jh["box"][3].get<int>(), h.box.height);
    constexpr double kPrintTol = 1e-4;
    EXPECT_NEAR(jh["center"][2].get<double>(), h.center_left[2], kPrintTol);
    EXPECT_NEAR(jh["score"].get<double>(), h.score, kPrintTol);
  }
  for (const char* k : {"rectify", "disparity", "skin", "heads", "total"}) {
    EXPECT_TRUE(j["timing_ms"].contains(k)) << k;
  }
}

// The fields come in the order docs/head.md documents (nlohmann ordered_json), a head without a
// floor has "height_m": null, and non-finite numbers never reach the text.
TEST(LocatePipeline, JsonKeepsTheDocumentedFieldOrder) {
  HeadLocatorResult r;
  HeadDetection h;
  h.box = {10, 20, 30, 40};
  h.center_left = {0.1, -0.2, 2.5};
  h.score = 0.61234567;
  r.heads = {h};
  r.floor_known = false;
  const nlohmann::ordered_json j = nlohmann::ordered_json::parse(locate_json(r, LocateTiming{}));
  const auto keys = [](const nlohmann::ordered_json& o) {
    std::vector<std::string> k;
    for (auto it = o.begin(); it != o.end(); ++it) k.push_back(it.key());
    return k;
  };
  EXPECT_EQ(keys(j), (std::vector<std::string>{"heads", "timing_ms", "search"}));
  EXPECT_EQ(keys(j["heads"][0]),
            (std::vector<std::string>{"box", "center", "score", "distance_m", "correlation",
                                      "skin_share", "relief_m", "height_m"}));
  EXPECT_EQ(keys(j["timing_ms"]),
            (std::vector<std::string>{"rectify", "disparity", "skin", "heads", "heads_prepare",
                                      "heads_search", "heads_verify", "total"}));
  EXPECT_EQ(keys(j["search"]),
            (std::vector<std::string>{"slices", "windows_total", "windows_in_geometry",
                                      "windows_scored", "floor_known"}));
  EXPECT_TRUE(j["heads"][0]["height_m"].is_null());
  EXPECT_DOUBLE_EQ(j["heads"][0]["score"].get<double>(), 0.6123);
  EXPECT_EQ(j["heads"][0]["box"][3].get<int>(), 40);
  EXPECT_FALSE(j["search"]["floor_known"].get<bool>());
}

TEST(LocateCommand, WritesJsonAndOverlay) {
  Fixture& f = fixture();
  const std::string args =
      "locate --rig " + (f.dir / "rig.yml").string() + " --skin-model " +
      (f.dir / "skin.yml").string() + " --left " + (f.dir / "left.png").string() + " --right " +
      (f.dir / "right.png").string() + " --json " + (f.dir / "cli.json").string() + " --overlay " +
      (f.dir / "overlay.png").string();
  ASSERT_EQ(run(args), 0);
  std::ifstream in(f.dir / "cli.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  EXPECT_EQ(j["heads"].size(), 2u);
  EXPECT_EQ(load_image(f.dir / "overlay.png").size(), f.scene.left.size());
}

// --pose-model adds "pose" (yaw, pitch, roll in degrees and a confidence 0..1) to each head and
// the pose time to timing_ms; a file that is not a pose model is an error naming it.
TEST(LocateCommand, PoseModelAddsPoseToEachHead) {
  Fixture& f = fixture();
  const std::string base =
      "locate --rig " + (f.dir / "rig.yml").string() + " --skin-model " +
      (f.dir / "skin.yml").string() + " --left " + (f.dir / "left.png").string() + " --right " +
      (f.dir / "right.png").string() + " --json " + (f.dir / "pose.json").string();
  ASSERT_EQ(run(base + " --overlay " + (f.dir / "pose.png").string() + " --pose-model " +
                (kRoot / "models/pose_default.yml.gz").string()),
            0);
  std::ifstream in(f.dir / "pose.json");
  const nlohmann::json j = nlohmann::json::parse(in);
  ASSERT_EQ(j["heads"].size(), 2u);
  int with_pose = 0;
  for (const auto& h : j["heads"]) {
    ASSERT_TRUE(h.contains("pose"));
    if (h["pose"].is_null()) continue;
    ++with_pose;
    for (const char* k : {"yaw_deg", "pitch_deg", "roll_deg", "confidence"}) {
      ASSERT_TRUE(h["pose"][k].is_number()) << k;
    }
    EXPECT_LE(std::abs(h["pose"]["yaw_deg"].get<double>()), 120.0);
    EXPECT_GE(h["pose"]["confidence"].get<double>(), 0.0);
    EXPECT_LE(h["pose"]["confidence"].get<double>(), 1.0);
  }
  EXPECT_GE(with_pose, 1);
  EXPECT_TRUE(j["timing_ms"]["pose"].is_number());
  std::string err;
  EXPECT_NE(run(base + " --pose-model " + (f.dir / "corrupt.yml").string(), &err), 0);
  EXPECT_NE(err.find("corrupt.yml"), std::string::npos) << err;
}

// The body and level-surface tests can be set (or switched off) on the command line; a value out
// of range is an error naming the option.
TEST(LocateCommand, BodyAndLevelTestsAreOptions) {
  Fixture& f = fixture();
  const std::string base =
      "locate --rig " + (f.dir / "rig.yml").string() + " --skin-model " +
      (f.dir / "skin.yml").string() + " --left " + (f.dir / "left.png").string() + " --right " +
      (f.dir / "right.png").string() + " --json " + (f.dir / "opts.json").string();
  ASSERT_EQ(run(base + " --min-below-fill 0 --max-level-share 1"), 0);
  std::ifstream in(f.dir / "opts.json");
  EXPECT_EQ(nlohmann::json::parse(in)["heads"].size(), 2u);
  std::string err;
  EXPECT_NE(run(base + " --min-below-fill 1.5", &err), 0);
  EXPECT_NE(err.find("min_below_fill"), std::string::npos) << err;
  EXPECT_NE(run(base + " --max-level-share -0.1", &err), 0);
  EXPECT_NE(err.find("max_level_share"), std::string::npos) << err;
}

TEST(LocateCommand, BadInputGivesClearMessages) {
  Fixture& f = fixture();
  const std::string pair = " --left " + (f.dir / "left.png").string() + " --right " +
                           (f.dir / "right.png").string() + " --json " +
                           (f.dir / "bad.json").string();
  std::string err;
  // A rig for another image size.
  EXPECT_NE(run("locate --rig " + (f.dir / "rig_320.yml").string() + " --skin-model " +
                    (f.dir / "skin.yml").string() + pair,
                &err),
            0);
  EXPECT_NE(err.find("320x240"), std::string::npos) << err;
  EXPECT_NE(err.find("640x480"), std::string::npos) << err;
  // A missing skin model.
  EXPECT_NE(run("locate --rig " + (f.dir / "rig.yml").string() + " --skin-model " +
                    (f.dir / "missing.yml").string() + pair,
                &err),
            0);
  EXPECT_NE(err.find("missing.yml"), std::string::npos) << err;
  // A corrupt skin model.
  EXPECT_NE(run("locate --rig " + (f.dir / "rig.yml").string() + " --skin-model " +
                    (f.dir / "corrupt.yml").string() + pair,
                &err),
            0);
  EXPECT_NE(err.find("corrupt.yml"), std::string::npos) << err;
  EXPECT_EQ(err.find("unexpected"), std::string::npos) << err;
  // A disparity range that is neither auto nor a count, and a nearest head at 0 m.
  for (const char* bad : {"--max-disparity 64x", "--max-disparity -3", "--max-disparity automatic",
                          "--nearest-head 0"}) {
    EXPECT_NE(run("locate --rig " + (f.dir / "rig.yml").string() + " --skin-model " +
                      (f.dir / "skin.yml").string() + pair + " " + bad,
                  &err),
              0)
        << bad;
    EXPECT_TRUE(err.find("max-disparity") != std::string::npos ||
                err.find("nearest head") != std::string::npos)
        << bad << ": " << err;
  }
  // A presmoothing outside 0 / 0.3..3 px names the option's field.
  EXPECT_NE(run("locate --rig " + (f.dir / "rig.yml").string() + " --skin-model " +
                    (f.dir / "skin.yml").string() + pair + " --presmooth 9",
                &err),
            0);
  EXPECT_NE(err.find("disparity.presmooth_sigma = 9"), std::string::npos) << err;
}

}  // namespace
}  // namespace headloc
