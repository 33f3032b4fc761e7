// Random workcell scenes for an evaluation that predicts unseen scenes (issue 11): mesh heads
// (ICT FaceKit identities mixed with random weights), skin albedo drawn from a scale of human skin
// tones (never from the skin training photos), articulated poses, children, caps and hard hats,
// people in front of walls and shelves, beside machine tops, partly hidden or cut by the image
// border, camera mountings from 1.2 to 3.5 m high and pitched 0 to 60 degrees (TRAIN's wide-base
// rigs to 65 degrees, with baselines up to 0.26 m: the disparity ranges of TEST's ceiling rigs).
//
// The scenes come in two disjoint domains, TRAIN and TEST: different head identities, skin tones,
// surface textures, camera mountings, lighting and (except the open floor) places. Choose any
// threshold on TRAIN and report on TEST. Each domain has named families (mountings x lighting);
// scene k of a domain uses family k modulo their number, and everything else is drawn from the
// seed: the same (domain, k, seed) gives the same scene.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/testing/head_mesh.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {

// The Monk Skin Tone scale (10 tones, light to dark; Google, CC BY 4.0), as 8-bit BGR.
cv::Vec3b monk_skin_tone(int tone);  // tone 1..10; throws OptionError otherwise

// The neutral ICT FaceKit head and its identities (data/heads).
struct HeadLibrary {
  std::shared_ptr<const HeadMesh> neutral;
  std::vector<std::shared_ptr<const HeadMesh>> identities;
};
// Loads dir/generic_neutral_mesh.obj.gz and dir/identity*.obj.gz (sorted); FileError if missing.
// max_vertices (HeadMeshLoadOptions::max_vertices) keeps only the head and neck of full ICT
// FaceKit meshes (kIctHeadVertices, e.g. ../shared/data/ict-facekit/FaceXModel); 0 keeps all.
inline constexpr int kIctHeadVertices = 11248;
HeadLibrary load_head_library(const std::filesystem::path& dir, int max_vertices = 0);

// Procedural surfaces appended to the photos: blotchy noise, a repetitive grating and a nearly
// textureless white wall (the hard cases for stereo matching).
void add_procedural_textures(SyntheticTextures& textures);
// load_synthetic_textures(dir) with add_procedural_textures: the textures random_workcell_scene
// and the pose data render with (dir: data/faces or another folder of face photos).
SyntheticTextures load_workcell_textures(const std::filesystem::path& dir);

enum class WorkcellDomain { kTrain, kTest };
const char* to_string(WorkcellDomain domain);

// kPillar, kBeam and kClutter are TRAIN-only places outside both domains' `places` lists (a
// development set or a training mix names them: head_eval --place, --train-mix), each disjoint
// in geometry from every TEST place: a post 0.1-0.3 m wide and 2.4-3.2 m high beside the person
// (its near face 0.1-0.6 m from the head's centre) or 0.3-0.7 m in front of it covering 5-40% of
// the head's width from one side (TEST's machine part in front is 0.5-0.9 m wide and ends below
// the crown); a horizontal bar 1.2-2.5 m long crossing 0.3 m below to 0.25 m above the head's
// centre, 0.15-0.5 m behind the person or 0.3-0.6 m in front (then at most 6 cm thick), held in
// the air; 2-3 crates or carts 0.25-0.5 m wide, 0.4 m up to 0.15 m above the head's centre high,
// standing 0.05-0.3 m beside the body.
enum class WorkcellPlace {
  kOpen,
  kWall,
  kShelf,
  kMachineTop,
  kHidden,
  kBorder,
  kPillar,
  kBeam,
  kClutter
};
const char* to_string(WorkcellPlace place);
// head_eval's names: open, wall, shelf, machine-top, hidden, border, pillar, beam, clutter;
// OptionError for another.
WorkcellPlace parse_workcell_place(const std::string& name);

// A training mix (head_eval --train-mix KIND:SHARE,...): the share of the fit and validation
// scenes drawn with every person at one place, or ("near") with heads 0.7-2 m away at the
// domain's own places. KIND is one of kWorkcellMixKinds; a scene's kind is taken from a hash of
// its seed against the shares summed in that order (border and near first, as before).
inline constexpr const char* kWorkcellMixKinds[] = {"border", "near", "pillar", "beam", "clutter"};
inline constexpr int kWorkcellMixKindCount = 5;
struct WorkcellMix {
  double shares[kWorkcellMixKindCount] = {};  // per kWorkcellMixKinds entry, 0..1, sum <= 1
  bool empty() const;
  // "border:0.2,pillar:0.15" (only the kinds with a share), "" when empty.
  std::string describe() const;
  // The kind (1..kWorkcellMixKindCount: kWorkcellMixKinds[kind - 1]) or 0 (none) that u (0..1)
  // falls in.
  int kind_at(double u) const;
};
// "KIND:SHARE,KIND:SHARE,...": OptionError naming the item for an unknown kind, a kind given twice,
// a share outside 0..1 or not a number, an item without ':', or shares summing above 1.
WorkcellMix parse_workcell_mix(const std::string& text);

struct WorkcellMounting {
  std::string name;
  double min_height_m, max_height_m;
  double min_pitch_deg, max_pitch_deg;
  double min_focal_px, max_focal_px;
  double min_baseline_m, max_baseline_m;
  cv::Size image_size;
};

struct WorkcellLighting {
  std::string name;
  cv::Vec3d light_dir;  // world, towards the light
  double min_ambient, max_ambient;
  double min_brightness, max_brightness;
};

// One domain's pools: what scenes of that domain are made of.
struct WorkcellDomainSpec {
  WorkcellDomain domain;
  std::vector<int> identities;    // indices into HeadLibrary::identities
  std::vector<int> skin_tones;    // Monk tones
  std::vector<int> textures;      // indices into SyntheticTextures::surfaces (after procedural)
  std::vector<int> poster_faces;  // indices into SyntheticTextures::heads for face posters
  std::vector<WorkcellMounting> mountings;
  std::vector<WorkcellLighting> lightings;
  std::vector<WorkcellPlace> places;
};
WorkcellDomainSpec workcell_domain(WorkcellDomain domain);

struct WorkcellPersonInfo {
  WorkcellPlace place = WorkcellPlace::kOpen;
  bool child = false;
  int skin_tone = 0;
  std::string facing;  // "facing", "turned" or "away"
};

struct WorkcellScene {
  SyntheticSceneOptions options;
  std::string mounting, lighting;        // family names
  std::vector<WorkcellPersonInfo> info;  // per person
};

struct WorkcellSceneOptions {
  int min_people = 1, max_people = 3;  // 1..6
  double min_head_depth_m = 0.9, max_head_depth_m = 4.5;
  double child_probability = 0.15;
  double poster_probability = 0.5;  // one face or group poster on a wall
  int threads = 2;
  void validate() const;
};

// Scene k of the domain, drawn from seed. textures must hold the procedural ones
// (add_procedural_textures); the head meshes are mixed and stored in options.head_meshes.
WorkcellScene random_workcell_scene(const WorkcellDomainSpec& spec, int k, std::uint64_t seed,
                                    const SyntheticTextures& textures, const HeadLibrary& heads,
                                    const WorkcellSceneOptions& options = {});

}  // namespace headloc
