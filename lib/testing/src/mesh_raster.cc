// The z-buffer rasteriser for meshes: per triangle, the three vertices projected by the pinhole
// camera, a bounding box, edge functions at pixel centres (integer coordinates, as the ray caster
// samples), screen-space barycentrics corrected by 1/Z for the attributes (perspective-correct),
// and Z itself from the interpolated 1/Z (exact for a planar triangle).
#include <algorithm>
#include <cmath>

#include "render_internal.h"

namespace headloc::render {
namespace {

constexpr double kNearZ = 0.02;  // metres: triangles closer than this are left out

struct Vertex {
  double u, v, inv_z;  // image position and 1/Z
  cv::Vec3d n;         // world normal
  cv::Vec3f albedo;
  cv::Vec2f uv;
};

std::vector<cv::Vec3d> vertex_normals(const HeadMesh& m) {
  std::vector<cv::Vec3d> n(m.vertices.size(), cv::Vec3d(0, 0, 0));
  for (const cv::Vec3i& t : m.triangles) {
    const cv::Vec3d a = m.vertices[static_cast<size_t>(t[0])];
    const cv::Vec3d b = m.vertices[static_cast<size_t>(t[1])];
    const cv::Vec3d c = m.vertices[static_cast<size_t>(t[2])];
    const cv::Vec3d fn = (b - a).cross(c - a);  // area-weighted
    for (int k = 0; k < 3; ++k) n[static_cast<size_t>(t[k])] += fn;
  }
  for (cv::Vec3d& v : n) {
    const double l = cv::norm(v);
    if (l > 0) v /= l;
  }
  return n;
}

struct Shading {
  const Camera& cam;
  const Lighting& light;
  const MeshInstance& inst;
};

void draw_triangle(const Shading& sh, const Vertex (&p)[3], std::uint16_t label,
                   const RasterTarget& tg) {
  const int w = tg.depth->cols, h = tg.depth->rows;
  const double area = (p[1].u - p[0].u) * (p[2].v - p[0].v) - (p[2].u - p[0].u) * (p[1].v - p[0].v);
  if (std::abs(area) < 1e-12) return;
  const int u0 = std::max(0, static_cast<int>(std::ceil(std::min({p[0].u, p[1].u, p[2].u}))));
  const int u1 = std::min(w - 1, static_cast<int>(std::floor(std::max({p[0].u, p[1].u, p[2].u}))));
  const int v0 = std::max(0, static_cast<int>(std::ceil(std::min({p[0].v, p[1].v, p[2].v}))));
  const int v1 = std::min(h - 1, static_cast<int>(std::floor(std::max({p[0].v, p[1].v, p[2].v}))));
  const bool textured = sh.inst.use_texture && sh.inst.mesh->textured();
  for (int v = v0; v <= v1; ++v) {
    float* zrow = tg.depth->ptr<float>(v);
    for (int u = u0; u <= u1; ++u) {
      // Barycentrics by edge functions; the sign of area makes both windings count (no culling:
      // caps are seen from inside too).
      const double e0 = ((p[1].u - u) * (p[2].v - v) - (p[2].u - u) * (p[1].v - v)) / area;
      const double e1 = ((p[2].u - u) * (p[0].v - v) - (p[0].u - u) * (p[2].v - v)) / area;
      const double e2 = 1.0 - e0 - e1;
      if (e0 < 0 || e1 < 0 || e2 < 0) continue;
      const double inv_z = e0 * p[0].inv_z + e1 * p[1].inv_z + e2 * p[2].inv_z;
      const double z = 1.0 / inv_z;
      if (!(z < static_cast<double>(zrow[u]))) continue;
      zrow[u] = static_cast<float>(z);
      if (tg.labels) tg.labels->at<std::uint16_t>(v, u) = label;
      if (!tg.colour) continue;
      const double w0 = e0 * p[0].inv_z * z, w1 = e1 * p[1].inv_z * z, w2 = e2 * p[2].inv_z * z;
      cv::Vec3d n = cv::normalize(w0 * p[0].n + w1 * p[1].n + w2 * p[2].n);
      if (n.dot(sh.cam.ray(u, v)) > 0) n = -n;  // the side the camera sees
      cv::Vec3f albedo;
      if (textured) {
        const cv::Vec2f t = static_cast<float>(w0) * p[0].uv + static_cast<float>(w1) * p[1].uv +
                            static_cast<float>(w2) * p[2].uv;
        albedo = sample(sh.inst.mesh->texture, t[0], 1.0 - static_cast<double>(t[1]),
                        false);  // OBJ v points up
      } else {
        albedo = static_cast<float>(w0) * p[0].albedo + static_cast<float>(w1) * p[1].albedo +
                 static_cast<float>(w2) * p[2].albedo;
      }
      const double shade =
          sh.light.ambient + (1 - sh.light.ambient) * std::max(0.0, n.dot(sh.light.dir));
      tg.colour->at<cv::Vec3f>(v, u) = albedo * static_cast<float>(shade * sh.light.gain);
    }
  }
}

}  // namespace

void raster_mesh(const MeshInstance& inst, const Camera& cam, const Lighting& light,
                 const RasterTarget& target) {
  const HeadMesh& m = *inst.mesh;
  const std::vector<cv::Vec3d> normals = vertex_normals(m);
  std::vector<Vertex> verts(m.vertices.size());
  std::vector<bool> near(m.vertices.size(), false);
  for (size_t i = 0; i < m.vertices.size(); ++i) {
    const cv::Vec3d pw = inst.origin + inst.rot * (inst.scale * cv::Vec3d(m.vertices[i]));
    const cv::Vec3d q = world_to_left(cam, pw);
    Vertex& vx = verts[i];
    near[i] = q[2] < kNearZ;
    vx.inv_z = near[i] ? 0.0 : 1.0 / q[2];
    vx.u = cam.cx + cam.f * q[0] * vx.inv_z;
    vx.v = cam.cy + cam.f * q[1] * vx.inv_z;
    vx.n = inst.rot * normals[i];
    vx.albedo = i < inst.albedo.size() ? inst.albedo[i] : cv::Vec3f(128, 128, 128);
    vx.uv = i < m.uv.size() ? m.uv[i] : cv::Vec2f(0, 0);
  }
  const Shading sh{cam, light, inst};
  for (const cv::Vec3i& t : m.triangles) {
    const auto a = static_cast<size_t>(t[0]), b = static_cast<size_t>(t[1]),
               c = static_cast<size_t>(t[2]);
    if (near[a] || near[b] || near[c]) continue;
    const float cz = (m.vertices[a][2] + m.vertices[b][2] + m.vertices[c][2]) / 3.f;
    const Vertex tri[3] = {verts[a], verts[b], verts[c]};
    draw_triangle(sh, tri, cz < inst.neck_z ? inst.neck_label : inst.label, target);
  }
}

}  // namespace headloc::render
