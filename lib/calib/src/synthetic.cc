#include "headloc/calib/synthetic.h"

#include <random>

#include <opencv2/calib3d.hpp>

namespace headloc {
namespace {

bool inside(const std::vector<cv::Point2f>& pts, cv::Size size, float margin) {
  for (const auto& p : pts)
    if (p.x < margin || p.y < margin || p.x > static_cast<float>(size.width) - margin ||
        p.y > static_cast<float>(size.height) - margin)
      return false;
  return true;
}

}  // namespace

std::vector<StereoView> make_synthetic_views(const SyntheticRig& rig, const BoardSpec& board,
                                             const SyntheticViewOptions& options) {
  std::mt19937_64 rng(options.seed);
  std::uniform_real_distribution<double> uni(-1.0, 1.0);
  std::normal_distribution<double> noise(0.0, options.noise_px);
  const std::vector<cv::Point3f> object = board_object_points(board);
  const cv::Point3d board_centre((board.cols - 1) * board.square_m / 2,
                                 (board.rows - 1) * board.square_m / 2, 0);
  std::vector<StereoView> views;
  for (int attempt = 0; static_cast<int>(views.size()) < options.views && attempt < 100000;
       ++attempt) {
    const double dist = options.min_distance_m +
                        (options.max_distance_m - options.min_distance_m) * (0.5 + 0.5 * uni(rng));
    const cv::Vec3d rvec(options.max_tilt_rad * uni(rng), options.max_tilt_rad * uni(rng),
                         0.3 * uni(rng));
    cv::Matx33d r;
    cv::Rodrigues(rvec, r);
    // Board centre at a random point of the left view at this distance.
    const cv::Vec3d centre(0.25 * dist * uni(rng), 0.2 * dist * uni(rng), dist);
    const cv::Vec3d t = centre - r * cv::Vec3d(board_centre.x, board_centre.y, 0);
    std::vector<cv::Point2f> left, right;
    cv::projectPoints(object, cv::Mat(rvec), cv::Mat(t), cv::Mat(rig.K1), cv::Mat(rig.D1), left);
    // Right: X_right = R (r X + t) + T.
    cv::Matx33d r_right = rig.R * r;
    cv::Vec3d rvec_right;
    cv::Rodrigues(r_right, rvec_right);
    const cv::Vec3d t_right = rig.R * t + rig.T;
    cv::projectPoints(object, cv::Mat(rvec_right), cv::Mat(t_right), cv::Mat(rig.K2),
                      cv::Mat(rig.D2), right);
    if (!inside(left, rig.image_size, 5) || !inside(right, rig.image_size, 5)) continue;
    for (auto* pts : {&left, &right})
      for (auto& p : *pts) {
        p.x += static_cast<float>(noise(rng));
        p.y += static_cast<float>(noise(rng));
      }
    views.push_back({static_cast<long>(views.size() + 1), left, right});
  }
  return views;
}

}  // namespace headloc
