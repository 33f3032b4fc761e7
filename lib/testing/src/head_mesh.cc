#include "headloc/testing/head_mesh.h"

#include <zlib.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>

#include <tiny_obj_loader.h>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc {

std::string read_maybe_gzip(const std::filesystem::path& path) {
  // gzread passes plain files through unchanged, so one reader serves .obj and .obj.gz.
  gzFile f = gzopen(path.c_str(), "rb");
  if (f == nullptr) throw FileError(path, "cannot open");
  std::string out;
  char buf[1 << 16];
  for (;;) {
    const int n = gzread(f, buf, sizeof buf);
    if (n < 0) {
      int code = 0;
      const std::string what = gzerror(f, &code);
      gzclose(f);
      throw FileError(path, "cannot decompress: " + what);
    }
    if (n == 0) break;
    out.append(buf, static_cast<size_t>(n));
  }
  gzclose(f);
  return out;
}

void center_head_mesh(HeadMesh& mesh) {
  if (mesh.vertices.empty()) return;
  float crown = -std::numeric_limits<float>::infinity();
  for (const cv::Vec3f& v : mesh.vertices) crown = std::max(crown, v[2]);
  const float chin = crown - static_cast<float>(mesh.head_height_m);
  cv::Vec3f lo(1e9f, 1e9f, 1e9f), hi(-1e9f, -1e9f, -1e9f);
  for (const cv::Vec3f& v : mesh.vertices) {
    if (v[2] < chin) continue;
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], v[k]);
      hi[k] = std::max(hi[k], v[k]);
    }
  }
  const cv::Vec3f c = (lo + hi) * 0.5f;
  for (cv::Vec3f& v : mesh.vertices) v -= c;
  mesh.crown_z = static_cast<double>(crown - c[2]);
  mesh.skull_half = cv::Vec3d((hi - lo) * 0.5f);
}

namespace {

// tinyobjloader's triangulated faces as vertex-index triangles; uv per vertex where the file
// gives texture coordinates (a vertex with two uvs keeps the last: enough for a seamless head).
// A face that names a vertex the file does not have is an error (a truncated or corrupt file);
// one beyond max_vertices is left out on purpose.
void convert_shapes(const std::filesystem::path& path, const tinyobj::attrib_t& attrib,
                    const std::vector<tinyobj::shape_t>& shapes, int max_vertices, HeadMesh& mesh) {
  const int n_all = static_cast<int>(attrib.vertices.size() / 3);
  const int n = max_vertices > 0 ? std::min(n_all, max_vertices) : n_all;
  const bool has_uv = !attrib.texcoords.empty();
  if (has_uv) mesh.uv.assign(static_cast<size_t>(n), cv::Vec2f(0, 0));
  for (const tinyobj::shape_t& s : shapes) {
    const auto& idx = s.mesh.indices;
    for (size_t f = 0; f + 2 < idx.size(); f += 3) {
      const cv::Vec3i t(idx[f].vertex_index, idx[f + 1].vertex_index, idx[f + 2].vertex_index);
      for (int k = 0; k < 3; ++k) {
        if (t[k] < 0 || t[k] >= n_all) {
          const std::string face = s.name.empty() ? "a face" : "a face of '" + s.name + "'";
          throw FileError(path, face + " uses vertex " + std::to_string(t[k] + 1) +
                                    " but the file has " + std::to_string(n_all) + " vertices");
        }
      }
      if (t[0] < 0 || t[1] < 0 || t[2] < 0 || t[0] >= n || t[1] >= n || t[2] >= n) continue;
      mesh.triangles.push_back(t);
      for (size_t k = 0; k < 3 && has_uv; ++k) {
        const int ti = idx[f + k].texcoord_index;
        if (ti < 0) continue;
        mesh.uv[static_cast<size_t>(t[static_cast<int>(k)])] =
            cv::Vec2f(attrib.texcoords[2 * static_cast<size_t>(ti)],
                      attrib.texcoords[2 * static_cast<size_t>(ti) + 1]);
      }
    }
  }
  mesh.vertices.reserve(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    const float* p = &attrib.vertices[3 * static_cast<size_t>(i)];
    mesh.vertices.emplace_back(-p[0], p[2], p[1]);  // (x, y up, z fwd) -> (-x, y fwd, z up)
  }
}

}  // namespace

HeadMesh load_head_mesh(const std::filesystem::path& path, const HeadMeshLoadOptions& options) {
  if (!(options.unit_m > 0)) throw FileError(path, "unit_m must be > 0");
  if (!(options.head_height_m >= 0.1 && options.head_height_m <= 0.4)) {
    throw FileError(
        path, "head_height_m = " + std::to_string(options.head_height_m) + ": expected 0.1..0.4");
  }
  std::istringstream in(read_maybe_gzip(path));
  tinyobj::attrib_t attrib;
  std::vector<tinyobj::shape_t> shapes;
  std::vector<tinyobj::material_t> materials;
  std::string warn, err;
  // No material reader: the renderer ignores .mtl files (a texture is given explicitly).
  const bool ok = tinyobj::LoadObj(&attrib, &shapes, &materials, &warn, &err, &in, nullptr, true);
  if (!ok) throw FileError(path, "not a readable OBJ mesh: " + err);
  HeadMesh mesh;
  mesh.head_height_m = options.head_height_m;
  convert_shapes(path, attrib, shapes, options.max_vertices, mesh);
  if (mesh.triangles.empty()) throw FileError(path, "no triangle in the OBJ mesh");
  for (cv::Vec3f& v : mesh.vertices) v *= static_cast<float>(options.unit_m);
  if (!options.texture.empty()) {
    if (mesh.uv.empty()) {
      throw FileError(path, "a texture (" + options.texture.string() +
                                ") was given but the mesh has no texture coordinates");
    }
    mesh.texture = load_image(options.texture, ImageMode::kColor);
  }
  center_head_mesh(mesh);
  return mesh;
}

HeadMesh mix_head_meshes(const HeadMesh& neutral, const std::vector<const HeadMesh*>& identities,
                         const std::vector<double>& weights) {
  if (identities.size() != weights.size()) {
    throw Error("mix_head_meshes: " + std::to_string(identities.size()) + " identities but " +
                std::to_string(weights.size()) + " weights");
  }
  HeadMesh out = neutral;
  for (size_t i = 0; i < identities.size(); ++i) {
    const HeadMesh& id = *identities[i];
    if (id.vertices.size() != neutral.vertices.size()) {
      throw Error("mix_head_meshes: identity " + std::to_string(i) + " has " +
                  std::to_string(id.vertices.size()) + " vertices, the neutral " +
                  std::to_string(neutral.vertices.size()) + ": not one topology");
    }
    // Each identity was centred on its own skull: the offsets between their origins add a
    // uniform translation here, which the re-centring below removes.
    const float w = static_cast<float>(weights[i]);
    for (size_t v = 0; v < out.vertices.size(); ++v) {
      out.vertices[v] += w * (id.vertices[v] - neutral.vertices[v]);
    }
  }
  center_head_mesh(out);
  return out;
}

}  // namespace headloc
