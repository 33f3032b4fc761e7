// Head meshes for the synthetic scenes: any Wavefront OBJ (plain or gzip-compressed .obj.gz, read
// with tinyobjloader), with an optional texture image, in the head frame the renderer uses.
//
// Head frame: metres, x lateral, y forward (the face looks along +y), z up, the origin at the
// head centre (the centre of the bounding box of the skull: every vertex within head_height_m of
// the crown). The centre is what the ground truth (SyntheticHead::center_left) reports for a mesh
// head, so a locator is scored against the same point it would estimate on an ellipsoid head.
// The loader expects the OBJ's usual head convention (+y up, +z forward, as ICT FaceKit and most
// scanners write) and converts it by a proper rotation (x, y, z)_obj -> (-x, z, y) so that the
// triangles keep their winding.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace headloc {

struct HeadMesh {
  std::vector<cv::Vec3f> vertices;        // head frame, metres
  std::vector<cv::Vec3i> triangles;       // vertex indices, counter-clockwise seen from outside
  std::vector<cv::Vec2f> uv;              // per vertex texture coordinates (empty: no texture)
  cv::Mat texture;                        // 8-bit BGR, or empty; used only with uv
  double head_height_m = 0.235;           // crown to chin: vertices lower than this are the neck
  double crown_z = 0.0;                   // z of the highest vertex, head frame
  cv::Vec3d skull_half{0.09, 0.1, 0.12};  // half extents of the skull's bounding box

  bool textured() const { return !uv.empty() && !texture.empty(); }
};

struct HeadMeshLoadOptions {
  double unit_m = 0.01;          // metres per OBJ unit (ICT FaceKit: centimetres); > 0
  double head_height_m = 0.235;  // crown to chin of the mesh, metres; 0.1..0.4
  // Keep only the first max_vertices vertices and the triangles that use no other (0 = all):
  // ICT FaceKit's head and neck are its vertices 0..11247, the rest is eyes, teeth and mouth.
  int max_vertices = 0;
  std::filesystem::path texture;  // optional texture image (needs texture coordinates)
};

// Reads path (.obj or .obj.gz). Throws FileError naming the file when it cannot be read or
// parsed, has no triangle, or a texture is given for a mesh without texture coordinates.
HeadMesh load_head_mesh(const std::filesystem::path& path, const HeadMeshLoadOptions& options = {});

// neutral + sum_i weights[i] (identities[i] - neutral), vertex by vertex; every mesh must have
// the neutral's vertex count (ICT FaceKit: one topology). The result is re-centred (head frame).
// Throws Error when the topologies differ or the counts of identities and weights do.
HeadMesh mix_head_meshes(const HeadMesh& neutral, const std::vector<const HeadMesh*>& identities,
                         const std::vector<double>& weights);

// Recomputes crown_z, skull_half and moves the origin to the skull centre (see above).
void center_head_mesh(HeadMesh& mesh);

// Decompresses a gzip file (or reads a plain one) into memory; throws FileError.
std::string read_maybe_gzip(const std::filesystem::path& path);

}  // namespace headloc
