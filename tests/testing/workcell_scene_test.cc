// Mesh heads (OBJ and .obj.gz reading, mixing), their rendering into both views, articulated
// poses, and the TRAIN/TEST workcell domains.
#include "headloc/testing/workcell_scene.h"

#include <zlib.h>

#include <unistd.h>
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <gtest/gtest.h>

#include "../common/rendered_scenes.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

using testing_scenes::bundled_heads;
using testing_scenes::workcell_textures;

namespace fs = std::filesystem;
const fs::path kData = fs::path(HEADLOC_SOURCE_DIR) / "data";

// A unit tetrahedron-like mesh in OBJ convention (+y up, +z forward), centimetres.
constexpr const char* kTinyObj =
    "v 0 0 0\nv 10 0 0\nv 0 20 0\nv 0 0 5\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n";

fs::path temp_dir() {
  fs::path d = fs::temp_directory_path() / ("headloc_mesh_test_" + std::to_string(::getpid()));
  fs::create_directories(d);
  return d;
}

TEST(HeadMesh, ReadsPlainAndGzipObjAlike) {
  const fs::path d = temp_dir();
  std::ofstream(d / "tiny.obj") << kTinyObj;
  gzFile g = gzopen((d / "tiny.obj.gz").c_str(), "wb");
  ASSERT_NE(g, nullptr);
  gzputs(g, kTinyObj);
  gzclose(g);
  HeadMeshLoadOptions lo;
  lo.head_height_m = 0.3;  // every vertex is skull
  const HeadMesh a = load_head_mesh(d / "tiny.obj", lo);
  const HeadMesh b = load_head_mesh(d / "tiny.obj.gz", lo);
  ASSERT_EQ(a.vertices.size(), 4u);
  EXPECT_EQ(a.triangles.size(), 4u);
  EXPECT_EQ(a.vertices, b.vertices);
  // OBJ y (up, 20 cm) becomes z; the origin is the skull box centre; the crown is 0.1 m up.
  EXPECT_NEAR(a.crown_z, 0.1, 1e-6);
  EXPECT_NEAR(a.skull_half[0], 0.05, 1e-6);   // x extent 10 cm
  EXPECT_NEAR(a.skull_half[1], 0.025, 1e-6);  // OBJ z (5 cm) is forward
  fs::remove_all(d);
}

TEST(HeadMesh, ReadsTextureCoordinatesAndTexture) {
  const fs::path d = temp_dir();
  std::ofstream(d / "tex.obj") << "v 0 0 0\nv 10 0 0\nv 0 20 0\nvt 0 0\nvt 1 0\nvt 0 1\n"
                                  "f 1/1 2/2 3/3\n";
  HeadMeshLoadOptions lo;
  lo.head_height_m = 0.3;
  lo.texture = kData / "faces/textures/aloe.jpg";
  const HeadMesh m = load_head_mesh(d / "tex.obj", lo);
  ASSERT_TRUE(m.textured());
  ASSERT_EQ(m.uv.size(), 3u);
  EXPECT_EQ(m.uv[1], cv::Vec2f(1, 0));
  EXPECT_EQ(m.uv[2], cv::Vec2f(0, 1));
  EXPECT_EQ(m.texture.type(), CV_8UC3);
  lo.texture = d / "missing.png";
  EXPECT_THROW(load_head_mesh(d / "tex.obj", lo), FileError);
  fs::remove_all(d);
}

TEST(HeadMesh, RejectsMissingMalformedAndUntexturedInput) {
  const fs::path d = temp_dir();
  EXPECT_THROW(load_head_mesh(d / "none.obj"), FileError);
  std::ofstream(d / "empty.obj") << "# nothing\nv 1 2 3\n";
  EXPECT_THROW(load_head_mesh(d / "empty.obj"), FileError);  // no triangle
  std::ofstream(d / "tiny.obj") << kTinyObj;
  HeadMeshLoadOptions lo;
  lo.texture = kData / "faces/textures/aloe.jpg";
  EXPECT_THROW(load_head_mesh(d / "tiny.obj", lo), FileError);  // no texture coordinates
  lo = {};
  lo.unit_m = 0;
  EXPECT_THROW(load_head_mesh(d / "tiny.obj", lo), FileError);
  fs::remove_all(d);
}

TEST(HeadMesh, IctHeadsAreHeadSizedAndMixOnOneTopology) {
  const HeadLibrary& lib = bundled_heads();
  ASSERT_GE(lib.identities.size(), 4u);
  const HeadMesh& n = *lib.neutral;
  EXPECT_EQ(n.vertices.size(), 11248u);
  EXPECT_GT(n.skull_half[0], 0.07);  // half width 7..14 cm (ears included)
  EXPECT_LT(n.skull_half[0], 0.14);
  EXPECT_GT(n.skull_half[1], 0.08);  // half depth, nose to back
  EXPECT_LT(n.skull_half[1], 0.14);
  const HeadMesh same = mix_head_meshes(n, {lib.identities[0].get()}, {0.0});
  for (size_t i = 0; i < n.vertices.size(); i += 997) {
    EXPECT_LT(cv::norm(same.vertices[i] - n.vertices[i]), 1e-5);
  }
  const HeadMesh other = mix_head_meshes(n, {lib.identities[0].get()}, {1.0});
  double moved = 0;
  for (size_t i = 0; i < n.vertices.size(); ++i)
    moved += cv::norm(other.vertices[i] - n.vertices[i]);
  EXPECT_GT(moved / static_cast<double>(n.vertices.size()), 0.002);  // the identity differs
  HeadMesh small = n;
  small.vertices.resize(10);
  EXPECT_THROW(mix_head_meshes(n, {&small}, {1.0}), Error);
  EXPECT_THROW(mix_head_meshes(n, {lib.identities[0].get()}, {}), Error);
}

SyntheticSceneOptions mesh_person_scene(SyntheticPose pose) {
  SyntheticSceneOptions o;
  o.image_size = {320, 240};
  o.focal_px = 240;
  o.noise_sigma = 0;
  o.head_meshes.push_back(bundled_heads().neutral);
  SyntheticPerson p;
  p.floor_xy_m = {0.1, 3.0};
  p.pose = pose;
  p.head_mesh = 0;
  p.skin_bgr = monk_skin_tone(5);
  o.people.push_back(p);
  return o;
}

TEST(MeshHead, TruthCentreDepthAndBothViewsAgree) {
  const SyntheticScene s =
      render_scene(mesh_person_scene(SyntheticPose::kClassic), workcell_textures());
  ASSERT_EQ(s.heads.size(), 1u);
  const SyntheticHead& h = s.heads[0];
  EXPECT_TRUE(h.in_image);
  EXPECT_GT(h.visible_fraction, 0.95) << h;
  const double f = s.rig.focal_px();
  const cv::Point2d c = s.rig.principal_point();
  const double u = c.x + f * h.center_left[0] / h.center_left[2];
  const double v = c.y + f * h.center_left[1] / h.center_left[2];
  EXPECT_NEAR(u, h.box_left.x + h.box_left.width / 2.0, 3.0) << h;
  // The visible head surface lies just in front of the centre (within a head's depth).
  int n = 0, agree = 0;
  for (int y = h.box_left.y; y < h.box_left.br().y; ++y) {
    for (int x = h.box_left.x; x < h.box_left.br().x; ++x) {
      if (label_kind(s.labels.at<std::uint16_t>(y, x)) != SyntheticLabel::kHead) continue;
      const float z = s.depth.at<float>(y, x);
      EXPECT_GT(z, h.center_left[2] - 0.16);
      EXPECT_LT(z, h.center_left[2] + 0.05);
      // The right view shows the same mesh at the true disparity (same colour).
      const float d = s.disparity.at<float>(y, x);
      // Linear interpolation between the two right pixels around x - d.
      const double xr = x - static_cast<double>(d);
      const int x0 = static_cast<int>(std::floor(xr));
      if (x0 < 0 || x0 + 1 >= s.right.cols) continue;
      const double t = xr - x0;
      ++n;
      const double b =
          (1 - t) * s.right.at<cv::Vec3b>(y, x0)[1] + t * s.right.at<cv::Vec3b>(y, x0 + 1)[1];
      agree += std::abs(s.left.at<cv::Vec3b>(y, x)[1] - b) <= 12;
    }
  }
  ASSERT_GT(n, 20) << h << " head pixels " << h.visible_pixels;
  EXPECT_GT(static_cast<double>(agree) / n, 0.8);
  EXPECT_NEAR(v, h.box_left.y + h.box_left.height / 2.0, 0.25 * h.box_left.height);
}

// The rasteriser against the ray caster: a sphere drawn as a mesh and as an ellipsoid primitive
// (same centre and radius) gives the same depth on every pixel both cover (the 48x96 facets are
// within 0.13 mm of the sphere): mesh placement, scale, projection, depth and the truth agree
// with the ray caster's.
TEST(MeshHead, RasterisedSphereMatchesRayCastSphere) {
  constexpr double kR = 0.11;
  auto sphere = std::make_shared<HeadMesh>();
  constexpr int kLat = 48, kLon = 96;
  for (int i = 0; i <= kLat; ++i) {
    for (int j = 0; j < kLon; ++j) {
      const double th = -CV_PI / 2 + CV_PI * i / kLat, ph = 2 * CV_PI * j / kLon;
      sphere->vertices.emplace_back(kR * std::cos(th) * std::cos(ph),
                                    kR * std::cos(th) * std::sin(ph), kR * std::sin(th));
    }
  }
  for (int i = 0; i < kLat; ++i) {
    for (int j = 0; j < kLon; ++j) {
      const int a = i * kLon + j, b = i * kLon + (j + 1) % kLon;
      sphere->triangles.emplace_back(a, b, b + kLon);
      sphere->triangles.emplace_back(a, b + kLon, a + kLon);
    }
  }
  sphere->head_height_m = 2 * kR;  // all of it is skull: scale 1 for a 0.22 m head
  center_head_mesh(*sphere);
  SyntheticSceneOptions o = mesh_person_scene(SyntheticPose::kClassic);
  o.image_size = {640, 480};
  o.focal_px = 480;
  o.head_meshes = {sphere};
  o.people[0].head_width_m = o.people[0].head_depth_m = o.people[0].head_height_m = 2 * kR;
  o.people[0].hair = false;
  const SyntheticScene mesh = render_scene(o, workcell_textures());
  o.people[0].head_mesh = -1;
  const SyntheticScene ray = render_scene(o, workcell_textures());
  EXPECT_LT(cv::norm(mesh.heads[0].center_left - ray.heads[0].center_left), 1e-6);
  int both = 0, only_one = 0;
  std::vector<double> diff;
  for (int y = 0; y < mesh.labels.rows; ++y) {
    for (int x = 0; x < mesh.labels.cols; ++x) {
      const bool a = label_kind(mesh.labels.at<std::uint16_t>(y, x)) == SyntheticLabel::kHead;
      const bool b = label_kind(ray.labels.at<std::uint16_t>(y, x)) == SyntheticLabel::kHead;
      if (a != b) ++only_one;
      if (!a || !b) continue;
      ++both;
      diff.push_back(
          std::abs(static_cast<double>(mesh.depth.at<float>(y, x) - ray.depth.at<float>(y, x))));
    }
  }
  ASSERT_GT(both, 500);
  // Facets are within 0.13 mm of the sphere; along a grazing ray at the rim that becomes a few mm.
  std::sort(diff.begin(), diff.end());
  EXPECT_LT(diff[diff.size() / 2], 0.0003);  // metres
  EXPECT_LT(diff[diff.size() * 95 / 100], 0.002);
  EXPECT_LT(only_one, both / 20);  // the outlines agree (pixels on the rim differ)
  EXPECT_NEAR(mesh.heads[0].visible_fraction, ray.heads[0].visible_fraction, 0.05);
}

TEST(MeshHead, PosesPutTheHeadWhereThePoseSays) {
  std::map<SyntheticPose, double> head_z;  // world height of the head centre
  for (int k = 1; k <= 8; ++k) {
    const auto pose = static_cast<SyntheticPose>(k);
    SyntheticSceneOptions o = mesh_person_scene(pose);
    o.people[0].height_m = 1.75;
    const SyntheticScene s = render_scene(o, workcell_textures());
    ASSERT_EQ(s.heads.size(), 1u);
    EXPECT_GT(s.heads[0].visible_pixels, 50) << to_string(pose);
    const cv::Vec4d fl = *s.rig.floor_plane;
    const cv::Vec3d c = s.heads[0].center_left;
    head_z[pose] = fl[0] * c[0] + fl[1] * c[1] + fl[2] * c[2] + fl[3];
  }
  EXPECT_NEAR(head_z[SyntheticPose::kStanding], 1.75 - 0.12, 0.08);
  for (SyntheticPose low : {SyntheticPose::kSitting, SyntheticPose::kCrouching,
                            SyntheticPose::kKneeling, SyntheticPose::kBending}) {
    EXPECT_LT(head_z[low], head_z[SyntheticPose::kStanding] - 0.3) << to_string(low);
    EXPECT_GT(head_z[low], 0.8) << to_string(low);
  }
}

TEST(MeshHead, HardHatCoversTheCrownAndCountsAsHead) {
  SyntheticSceneOptions o = mesh_person_scene(SyntheticPose::kStanding);
  const SyntheticScene bare = render_scene(o, workcell_textures());
  o.people[0].headwear = SyntheticHeadwear::kHardHat;
  const SyntheticScene hat = render_scene(o, workcell_textures());
  EXPECT_GT(hat.heads[0].visible_pixels, bare.heads[0].visible_pixels);
  EXPECT_LT(hat.heads[0].box_left.y, bare.heads[0].box_left.y);  // the hat rises above the crown
}

// The verifier is trained on TRAIN and judged on TEST: TRAIN's rigs must ask for every disparity
// range TEST's do (f B from the smallest to the largest), yet no TEST focal length or baseline
// may lie inside a TRAIN mounting's range (the mountings stay disjoint families).
TEST(Workcell, TrainMountingsSpanTestDisparityRangesWithOwnFocalsAndBaselines) {
  const WorkcellDomainSpec tr = workcell_domain(WorkcellDomain::kTrain);
  const WorkcellDomainSpec te = workcell_domain(WorkcellDomain::kTest);
  double tr_min = 1e9, tr_max = 0, te_min = 1e9, te_max = 0;
  for (const auto& m : tr.mountings) {
    tr_min = std::min(tr_min, m.min_focal_px * m.min_baseline_m);
    tr_max = std::max(tr_max, m.max_focal_px * m.max_baseline_m);
  }
  for (const auto& n : te.mountings) {
    te_min = std::min(te_min, n.min_focal_px * n.min_baseline_m);
    te_max = std::max(te_max, n.max_focal_px * n.max_baseline_m);
    for (const auto& m : tr.mountings) {
      const bool focal_apart = m.max_focal_px <= n.min_focal_px || m.min_focal_px >= n.max_focal_px;
      const bool baseline_apart =
          m.max_baseline_m <= n.min_baseline_m || m.min_baseline_m >= n.max_baseline_m;
      EXPECT_TRUE(focal_apart) << m.name << " vs " << n.name;
      EXPECT_TRUE(baseline_apart) << m.name << " vs " << n.name;
    }
  }
  EXPECT_LE(tr_min, te_min);
  // 0.8 m (headloc locate's nearest head) at 256 disparities is f B = 204.8 px m.
  EXPECT_GE(tr_max, std::min(te_max, 256 * 0.8));
  EXPECT_GE(te_max, 256 * 0.8 * 0.75);  // TEST does ask for ranges near the cap (the case above)
}

TEST(Workcell, DomainsAreDisjointAndScenesDeterministic) {
  const WorkcellDomainSpec tr = workcell_domain(WorkcellDomain::kTrain);
  const WorkcellDomainSpec te = workcell_domain(WorkcellDomain::kTest);
  const auto disjoint = [](const std::vector<int>& a, const std::vector<int>& b) {
    return std::none_of(a.begin(), a.end(),
                        [&](int x) { return std::find(b.begin(), b.end(), x) != b.end(); });
  };
  EXPECT_TRUE(disjoint(tr.identities, te.identities));
  EXPECT_TRUE(disjoint(tr.skin_tones, te.skin_tones));
  EXPECT_TRUE(disjoint(tr.textures, te.textures));
  EXPECT_TRUE(disjoint(tr.poster_faces, te.poster_faces));
  for (const auto& m : tr.mountings) {
    for (const auto& n : te.mountings) EXPECT_NE(m.name, n.name);
  }
  // Face posters never show the skin-photo crops (pratheepan_*, sorted after dlib_*).
  for (int i : tr.poster_faces) EXPECT_LT(i, 11);
  for (int i : te.poster_faces) EXPECT_LT(i, 11);
  WorkcellSceneOptions wo;
  wo.max_people = 2;
  const WorkcellScene a = random_workcell_scene(te, 0, 7, workcell_textures(), bundled_heads(), wo);
  const WorkcellScene b = random_workcell_scene(te, 0, 7, workcell_textures(), bundled_heads(), wo);
  ASSERT_FALSE(a.options.people.empty());
  ASSERT_EQ(a.options.people.size(), b.options.people.size());
  SyntheticSceneOptions sa = a.options, sb = b.options;
  sa.image_size = sb.image_size = {320, 180};
  sa.focal_px = sb.focal_px = a.options.focal_px / 4;
  const SyntheticScene ra = render_scene(sa, workcell_textures()),
                       rb = render_scene(sb, workcell_textures());
  EXPECT_EQ(cv::norm(ra.left, rb.left, cv::NORM_INF), 0.0);
  for (const SyntheticPerson& p : a.options.people) {
    EXPECT_GE(p.head_mesh, 0);
    EXPECT_NE(p.skin_bgr, cv::Vec3b(0, 0, 0));  // a skin tone, not a photo
  }
  EXPECT_THROW(monk_skin_tone(0), OptionError);
  WorkcellSceneOptions bad;
  bad.min_people = 0;
  EXPECT_THROW(random_workcell_scene(te, 0, 7, workcell_textures(), bundled_heads(), bad),
               OptionError);
}

// The TRAIN-only places (a pillar, a beam, clutter) are reached only by name (head_eval --place,
// --train-mix): neither domain draws them, and the domains' own places are those of the docs.
TEST(Workcell, TrainOnlyPlacesStayOutOfBothDomainsAndParse) {
  using P = WorkcellPlace;
  EXPECT_EQ(workcell_domain(WorkcellDomain::kTrain).places,
            (std::vector<P>{P::kOpen, P::kWall, P::kMachineTop}));
  EXPECT_EQ(workcell_domain(WorkcellDomain::kTest).places,
            (std::vector<P>{P::kOpen, P::kShelf, P::kHidden, P::kBorder}));
  EXPECT_EQ(parse_workcell_place("pillar"), P::kPillar);
  EXPECT_EQ(parse_workcell_place("beam"), P::kBeam);
  EXPECT_EQ(parse_workcell_place("clutter"), P::kClutter);
  EXPECT_EQ(parse_workcell_place("machine-top"), P::kMachineTop);
  EXPECT_THROW(parse_workcell_place("Pillar"), OptionError);
  EXPECT_THROW(parse_workcell_place(""), OptionError);
}

TEST(Workcell, TrainingMixParsesItsKindsAndRejectsMalformedOnes) {
  const WorkcellMix m = parse_workcell_mix("pillar:0.15,beam:0.1,border:0.2");
  EXPECT_DOUBLE_EQ(m.shares[0], 0.2);
  EXPECT_DOUBLE_EQ(m.shares[1], 0.0);
  EXPECT_DOUBLE_EQ(m.shares[2], 0.15);
  EXPECT_DOUBLE_EQ(m.shares[3], 0.1);
  EXPECT_DOUBLE_EQ(m.shares[4], 0.0);
  EXPECT_EQ(m.describe(), "border:0.2,pillar:0.15,beam:0.1");
  // Shares summed in kWorkcellMixKinds' order, border and near first (the old --train-mix).
  EXPECT_EQ(m.kind_at(0.0), 1);
  EXPECT_EQ(m.kind_at(0.19), 1);
  EXPECT_EQ(m.kind_at(0.21), 3);
  EXPECT_EQ(m.kind_at(0.36), 4);
  EXPECT_EQ(m.kind_at(0.46), 0);
  const WorkcellMix old = parse_workcell_mix("near:0.1,border:0.2");
  EXPECT_EQ(old.kind_at(0.19), 1);
  EXPECT_EQ(old.kind_at(0.25), 2);
  EXPECT_EQ(old.kind_at(0.31), 0);
  EXPECT_TRUE(WorkcellMix{}.empty());
  EXPECT_FALSE(parse_workcell_mix("clutter:0.5").empty());
  for (const char* bad :
       {"", "pillar", "pillar:", "pillar:x", "pillar:0.1x", "pillar:-0.1", "pillar:1.5", "post:0.1",
        "pillar:0.1,pillar:0.2", "border:0.6,beam:0.5", ":0.1", "pillar:nan"}) {
    EXPECT_THROW(parse_workcell_mix(bad), OptionError) << bad;
  }
}

// One person at a TRAIN-only place, rendered at half size with the place's boxes and without
// them: the boxes stand where the place says, and the head's visibility labels stay right (the
// projection is the same, every head pixel the occluder takes is the occluder's, visible_pixels
// counts the label image).
struct PlaceCase {
  WorkcellScene ws;
  SyntheticScene with, without;
};

PlaceCase render_place(WorkcellPlace place, std::uint64_t seed) {
  WorkcellDomainSpec spec = workcell_domain(WorkcellDomain::kTrain);
  spec.places = {place};
  WorkcellSceneOptions wo;
  wo.min_people = wo.max_people = 1;
  wo.max_head_depth_m = 2.5;
  wo.poster_probability = 0;
  PlaceCase c{random_workcell_scene(spec, static_cast<int>(seed % 6), seed, workcell_textures(),
                                    bundled_heads(), wo),
              {},
              {}};
  SyntheticSceneOptions o = c.ws.options;
  o.image_size = {o.image_size.width / 2, o.image_size.height / 2};
  o.focal_px /= 2;
  c.with = render_scene(o, workcell_textures());
  o.boxes.clear();
  c.without = render_scene(o, workcell_textures());
  return c;
}

// The share of the head's unoccluded pixels that the place's boxes take; checks the labels.
double covered_share(const PlaceCase& c) {
  EXPECT_EQ(c.with.heads.size(), 1u);
  EXPECT_EQ(c.without.heads.size(), 1u);
  if (c.with.heads.size() != 1 || c.without.heads.size() != 1) return 0;
  const SyntheticHead &a = c.with.heads[0], &b = c.without.heads[0];
  EXPECT_EQ(a.projected_pixels, b.projected_pixels);
  const cv::Mat head_a = c.with.labels == make_label(SyntheticLabel::kHead, 0);
  const cv::Mat head_b = c.without.labels == make_label(SyntheticLabel::kHead, 0);
  EXPECT_EQ(a.visible_pixels, cv::countNonZero(head_a));
  EXPECT_EQ(b.visible_pixels, cv::countNonZero(head_b));
  cv::Mat box_a(c.with.labels.size(), CV_8U, cv::Scalar(0));
  for (int v = 0; v < box_a.rows; ++v) {
    for (int u = 0; u < box_a.cols; ++u) {
      box_a.at<uchar>(v, u) =
          label_kind(c.with.labels.at<std::uint16_t>(v, u)) == SyntheticLabel::kBox ? 255 : 0;
    }
  }
  // Where the head was and is no longer, the place's box is (nothing else moved).
  EXPECT_EQ(cv::countNonZero(head_b & ~head_a & ~box_a), 0);
  EXPECT_EQ(cv::countNonZero(head_a & ~head_b), 0);
  EXPECT_LE(a.visible_pixels, b.visible_pixels);
  return b.visible_pixels > 0 ? 1.0 - static_cast<double>(a.visible_pixels) / b.visible_pixels
                              : 0.0;
}

TEST(Workcell, TrainOnlyPlacesPutTheirOccludersBesideOrBeforeTheHead) {
  int pillars_in_front = 0, beams_in_front = 0;
  double most_covered = 0;
  for (std::uint64_t seed = 9000; seed < 9008; ++seed) {
    for (WorkcellPlace place :
         {WorkcellPlace::kPillar, WorkcellPlace::kBeam, WorkcellPlace::kClutter}) {
      const PlaceCase c = render_place(place, seed);
      ASSERT_EQ(c.ws.options.people.size(), 1u) << seed;
      EXPECT_EQ(c.ws.info[0].place, place);
      const SyntheticPerson& p = c.ws.options.people[0];
      // A pillar and a beam stand against the head (its centre on the floor: the left camera
      // is at the world's (0, 0, height), pitched down by tilt_rad), clutter beside the feet.
      const cv::Vec3d h = c.without.heads[0].center_left;
      const double ct = std::cos(c.ws.options.tilt_rad), st = std::sin(c.ws.options.tilt_rad);
      const cv::Point2d xy = place == WorkcellPlace::kClutter
                                 ? p.floor_xy_m
                                 : cv::Point2d(h[0], -st * h[1] + ct * h[2]);
      const cv::Point2d dir = xy * (1.0 / cv::norm(xy));
      const double h_z = c.ws.options.camera_height_m - ct * h[1] - st * h[2];
      constexpr double kTol = 0.03;  // the skull box's centre against the renderer's head centre
      const cv::Point2d side(-dir.y, dir.x);
      const auto& boxes = c.ws.options.boxes;
      const double covered = covered_share(c);
      for (const SyntheticBox& b : boxes) {
        const cv::Point2d rel = b.floor_xy_m - xy;
        const double along = rel.dot(dir), across = std::abs(rel.dot(side));
        if (place == WorkcellPlace::kPillar) {
          EXPECT_GE(b.size_m[0], 0.1);
          EXPECT_LE(b.size_m[0], 0.3);
          EXPECT_GE(b.size_m[2], 2.4);  // above every head
          EXPECT_EQ(b.bottom_m, 0.0);
          const bool beside = std::abs(along) <= 0.15 + kTol;
          if (beside) {
            EXPECT_GE(across - b.size_m[0] / 2, 0.1 - kTol);
            EXPECT_LE(across - b.size_m[0] / 2, 0.6 + kTol);
          } else {
            EXPECT_LE(along, -0.15) << seed;  // nearer the camera
            EXPECT_GE(along, -0.7 - kTol) << seed;
            EXPECT_LE(across, 0.08 + b.size_m[0] / 2 + kTol) << seed;
            ++pillars_in_front;
            most_covered = std::max(most_covered, covered);
            // It hides a part of the head, never most of it (the head stays a visible one).
            EXPECT_LT(covered, 0.5) << seed;
          }
        } else if (place == WorkcellPlace::kBeam) {
          EXPECT_GT(b.bottom_m, 0.29);  // held in the air
          EXPECT_LE(b.bottom_m + b.size_m[2], p.height_m + 0.3);
          EXPECT_GE(b.size_m[0], 1.2);
          EXPECT_LE(b.size_m[1], 0.1);
          EXPECT_LE(across, 0.4 + kTol);
          EXPECT_GE(b.bottom_m + b.size_m[2] / 2, h_z - 0.3 - kTol);
          EXPECT_LE(b.bottom_m + b.size_m[2] / 2, h_z + 0.25 + kTol);
          if (along < 0) {
            EXPECT_LE(b.size_m[2], 0.06);
            ++beams_in_front;
            EXPECT_LT(covered, 0.5) << seed;
          } else {
            EXPECT_GE(along, 0.15 - kTol);
            EXPECT_LT(covered, 0.5) << seed;  // behind the person (a bent head may reach it)
          }
        } else {
          EXPECT_GE(across - b.size_m[0] / 2, 0.2 + 0.05 - 1e-9);  // beside the body
          EXPECT_LE(std::abs(along), 0.25 + 1e-9);
          EXPECT_LE(b.size_m[2], p.height_m + 0.15);
        }
      }
      const size_t expected_min = place == WorkcellPlace::kClutter ? 2 : 1;
      const size_t expected_max = place == WorkcellPlace::kClutter ? 3 : 1;
      EXPECT_GE(boxes.size(), expected_min);
      EXPECT_LE(boxes.size(), expected_max);
    }
  }
  EXPECT_GT(pillars_in_front, 0);
  EXPECT_GT(beams_in_front, 0);
  EXPECT_GT(most_covered, 0.05);  // a pillar in front does hide part of a head
  // Deterministic: the same seed draws the same boxes.
  const PlaceCase a = render_place(WorkcellPlace::kPillar, 9003);
  const PlaceCase b = render_place(WorkcellPlace::kPillar, 9003);
  EXPECT_EQ(cv::norm(a.with.left, b.with.left, cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace headloc
