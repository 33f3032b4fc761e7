// A static rendered cell for the moved-camera check (lib/monitor rig_check.h) and the presence
// model: a random cell of the synthetic scene generator (boxes, posters, nobody), its learned
// background (30 noisy frames through the monitor's disparity engine), and frames made on demand
// with fresh sensor noise, a gain (a light step on both cameras) and a bump of the right camera
// (a rotation about its centre: the image warped by K R K^-1). Used by tests/monitor and by
// bench/monitor rig_check_eval, so that the test's cells and the evaluation's are the same.
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

#include "headloc/core/rig.h"
#include "headloc/monitor/foreground.h"
#include "headloc/stereo/disparity.h"
#include "headloc/testing/synthetic_scene.h"

namespace headloc {

struct StaticCellFrame {
  cv::Mat left, right, disparity;  // BGR, BGR, CV_32F (the engine's output)
};

// The random cell of seed (people: how many people the generator places; scale 1 = 320x240,
// 2 = 640x480, focal 240 px per scale).
SyntheticSceneOptions static_cell_options(std::uint64_t seed, int people,
                                          const SyntheticTextures& textures, int scale = 1);

// image plus Gaussian noise (sigma 1.5 grey levels, from seed) times gain.
cv::Mat add_static_cell_noise(const cv::Mat& image, std::uint64_t seed, double gain = 1.0);

// right as seen by a camera rotated about its centre by angle_deg about axis (0 x: pitch, 1 y:
// yaw, 2 z: roll); angle 0 returns right itself.
cv::Mat bump_right_image(const cv::Mat& right, const Rig& rig, int axis, double angle_deg);

class StaticCell {
 public:
  // textures: load_synthetic_textures() of data/faces (used while constructing only).
  StaticCell(std::uint64_t seed, const SyntheticTextures& textures, int scale = 1);

  // Frame i of the empty cell (noise seeded by the cell's seed and i).
  StaticCellFrame frame(int i, double gain = 1.0, int axis = 0, double angle_deg = 0);
  // Frame i of another rendering of the same rig (a person in the cell, say).
  StaticCellFrame make(const cv::Mat& left, const cv::Mat& right, int i, double gain, int axis,
                       double angle_deg);

  const Rig& rig() const { return scene_.rig; }
  const BackgroundModel& background() const { return background_; }
  std::uint64_t seed() const { return seed_; }

 private:
  std::uint64_t seed_;
  SyntheticScene scene_;
  DisparityEngine engine_;
  BackgroundModel background_;
};

}  // namespace headloc
