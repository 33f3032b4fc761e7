// Internals of the people builder (scene_people.cc, scene_bodies.cc): what one person adds to a
// scene, and where its head is.
#pragma once

#include <vector>

#include "render_internal.h"

namespace headloc::render {

// Where a person's head went: an ellipsoid primitive or one or more mesh instances (the head,
// then its cap or hard hat).
struct HeadPlacement {
  int person = 0;
  cv::Vec3d center;  // world
  int prim = -1;     // index into SceneParts::prims, or -1 for a mesh head
  std::vector<int> meshes;
};

struct SceneParts {
  std::vector<Primitive> prims;
  std::vector<MeshInstance> meshes;
  std::vector<HeadPlacement> heads;  // one per person, in order
};

struct PersonFrame {
  cv::Point2d floor;
  double alpha;
  cv::Matx33d rot;
  cv::Vec3d world(const cv::Vec3d& local) const {
    return cv::Vec3d(floor.x, floor.y, 0) + rot * local;
  }
};
PersonFrame person_frame(const SyntheticPerson& p);

// World yaw that turns local +y towards the camera's foot, plus the person's own yaw.
double facing_alpha(cv::Point2d xy, double yaw);

// The skin colour of a person (skin_bgr, or the mean of the face photo).
cv::Vec3f person_skin(const SyntheticPerson& p, const SyntheticTextures& tex);

struct HeadPose {
  cv::Vec3d center_local;  // head centre, person frame
  double pitch = 0.0;      // forward pitch of the head, radians
};
void add_head(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
              const SyntheticTextures& tex, const HeadPose& pose, SceneParts& parts);

// The original standing or sitting body (SyntheticPose::kClassic).
void add_classic_body(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
                      const SyntheticTextures& tex, SceneParts& parts);
// An articulated body in p.pose.
void add_posed_body(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
                    const SyntheticTextures& tex, SceneParts& parts);
// Either of the two, with the head.
void add_person(const SyntheticPerson& p, int index, const SyntheticSceneOptions& o,
                const SyntheticTextures& tex, SceneParts& parts);

}  // namespace headloc::render
