// The head mesh options that monitor-make-scene, monitor-make-sequence and pose_eval share:
// --head-mesh FILE.obj[.gz] [--head-texture IMG] [--mesh-unit-m U] [--head-height-m H]
// [--mesh-max-vertices N], read by load_worn_head_mesh (lib/testing scene_folder.h). Header-only;
// the includer links headloc::testing.
#pragma once

#include <cmath>
#include <memory>
#include <string>

#include <boost/program_options.hpp>

#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/testing/scene_folder.h"

namespace headloc::app {

struct HeadMeshArgs {
  std::string mesh;     // "" = none given
  std::string texture;  // "" = none
  double unit_m = 0.01;
  double head_height_m = 0.235;
  int max_vertices = 0;
};

inline void add_head_mesh_options(po::options_description& desc, HeadMeshArgs& a) {
  desc.add_options()(
      "head-mesh", po::value(&a.mesh),
      "a head mesh, Wavefront OBJ (.obj or gzip .obj.gz; any topology, e.g. a scanned head), "
      "+y up and +z forward (the face), as ICT FaceKit and most scanners write")(
      "head-texture", po::value(&a.texture),
      "an image the mesh's texture coordinates (vt) map onto the head (PNG, JPEG); "
      "without it the head gets a skin tone and hair")(
      "mesh-unit-m", value_with_default(&a.unit_m),
      "metres per OBJ unit: 0.01 centimetres (ICT FaceKit), 0.001 millimetres, 1 metres")(
      "head-height-m", value_with_default(&a.head_height_m),
      "crown to chin of the mesh, metres (0.1..0.4; monitor-make-scene, which shows the mesh at "
      "its own size, 0.16..0.30): vertices lower are the neck; the head "
      "centre (the truth) is the centre of the skull's bounding box above it")(
      "mesh-max-vertices", po::value(&a.max_vertices)->default_value(a.max_vertices),
      "keep only the first N vertices (0: all; 11248 keeps the head and neck of a full ICT "
      "FaceKit mesh, without eyes, teeth and mouth)");
}

// The mesh of the options, or nullptr when --head-mesh was not given (then --head-texture and
// the other mesh options must not be given either).
inline std::shared_ptr<const HeadMesh> load_head_mesh_arg(const HeadMeshArgs& a,
                                                          const po::variables_map& vm) {
  if (a.mesh.empty()) {
    for (const char* o : {"head-texture", "mesh-unit-m", "head-height-m", "mesh-max-vertices"}) {
      if (vm.count(o) && !vm[o].defaulted()) {
        throw OptionError(std::string("--") + o + " needs --head-mesh");
      }
    }
    return nullptr;
  }
  require_option(std::isfinite(a.unit_m) && a.unit_m > 0, "--mesh-unit-m", std::to_string(a.unit_m),
                 "> 0 (metres per OBJ unit)");
  require_option(a.head_height_m >= 0.1 && a.head_height_m <= 0.4, "--head-height-m",
                 std::to_string(a.head_height_m), "0.1..0.4 (metres)");
  require_option(a.max_vertices >= 0, "--mesh-max-vertices", std::to_string(a.max_vertices),
                 ">= 0");
  HeadMeshLoadOptions lo;
  lo.unit_m = a.unit_m;
  lo.head_height_m = a.head_height_m;
  lo.max_vertices = a.max_vertices;
  lo.texture = a.texture;
  return load_worn_head_mesh(a.mesh, lo);
}

}  // namespace headloc::app
