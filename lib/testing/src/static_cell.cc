#include "headloc/testing/static_cell.h"

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "headloc/head/locate_pipeline.h"

namespace headloc {
namespace {

constexpr double kNoiseSigma = 1.5;

// The monitor's disparity (the workcell pipeline's options), at the cell's size.
DisparityOptions engine_options(int scale) {
  DisparityOptions o = LocatePipelineOptions::workcell_defaults().disparity;
  o.max_disparity = 48 * scale;
  o.threads = 2;
  return o;
}

}  // namespace

SyntheticSceneOptions static_cell_options(std::uint64_t seed, int people,
                                          const SyntheticTextures& textures, int scale) {
  RandomSceneOptions ro;
  ro.min_people = ro.max_people = people;
  ro.min_boxes = 1;
  ro.max_boxes = 3;
  ro.min_posters = 0;
  ro.max_posters = 2;
  ro.base.image_size = {320 * scale, 240 * scale};
  ro.base.focal_px = 240.0 * scale;
  ro.base.noise_sigma = 0;  // added per frame
  ro.base.threads = 2;
  return random_scene_options(ro, seed, textures);
}

cv::Mat add_static_cell_noise(const cv::Mat& image, std::uint64_t seed, double gain) {
  cv::Mat noise(image.size(), CV_32FC3), f;
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0, kNoiseSigma);
  image.convertTo(f, CV_32FC3, gain);
  cv::Mat out;
  const cv::Mat sum = f + noise;
  sum.convertTo(out, CV_8UC3);
  return out;
}

cv::Mat bump_right_image(const cv::Mat& right, const Rig& rig, int axis, double angle_deg) {
  if (angle_deg == 0) return right;
  cv::Vec3d w(0, 0, 0);
  w[axis] = angle_deg * CV_PI / 180;
  cv::Matx33d R;
  cv::Rodrigues(w, R);
  const cv::Matx33d K = rig.P2.get_minor<3, 3>(0, 0);
  cv::Mat out;
  cv::warpPerspective(right, out, cv::Mat(K * R * K.inv()), right.size(), cv::INTER_LINEAR,
                      cv::BORDER_REPLICATE);
  return out;
}

StaticCell::StaticCell(std::uint64_t seed, const SyntheticTextures& textures, int scale)
    : seed_(seed),
      scene_(render_scene(static_cell_options(seed, 0, textures, scale), textures)),
      engine_(engine_options(scale)) {
  BackgroundLearner learner;
  for (int i = 0; !learner.done(); ++i) learner.add(frame(1000 + i).disparity);
  background_ = learner.finish();
}

StaticCellFrame StaticCell::frame(int i, double gain, int axis, double angle_deg) {
  return make(scene_.left, scene_.right, i, gain, axis, angle_deg);
}

StaticCellFrame StaticCell::make(const cv::Mat& left, const cv::Mat& right, int i, double gain,
                                 int axis, double angle_deg) {
  StaticCellFrame f;
  f.left = add_static_cell_noise(left, seed_ * 100000 + 2 * i, gain);
  f.right = bump_right_image(add_static_cell_noise(right, seed_ * 100000 + 2 * i + 1, gain),
                             scene_.rig, axis, angle_deg);
  f.disparity = engine_.compute(f.left, f.right).disparity.clone();
  return f;
}

}  // namespace headloc
