// headloc oak-import: a Luxonis OAK-D recording (left.mp4, right.mp4, DepthAI calib.json) as a
// headloc replay folder (docs/file-formats.md) with a rig file, so that `headloc-monitor --replay`
// and the other tools read real stereo data.
//
// calib.json (DepthAI calibration, version 6): cameraData is a list of [socket, data]; data has
// intrinsicMatrix (3x3, pixels at width x height), distortionCoeff (14 terms in OpenCV's rational +
// thin-prism + tilt order) and extrinsics {rotationMatrix, translation (cm), toCameraSocket}: the
// transform x_to = R x_from + T, which is the rig's right_from_left convention when from is the
// left socket and to the right one. The rig's rectification comes from cv::stereoRectify.
#include <fstream>
#include <iostream>

#include <nlohmann/json.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "commands.h"
#include "common/cli.h"
#include "headloc/core/error.h"
#include "headloc/core/rig.h"
#include "headloc/io/replay.h"

namespace headloc::app {
namespace {

using nlohmann::json;

const json& camera_of(const json& calib, int socket, const std::filesystem::path& path) {
  if (!calib.contains("cameraData") || !calib["cameraData"].is_array()) {
    throw FileError(path, "no cameraData list (not a DepthAI calibration)");
  }
  for (const json& entry : calib["cameraData"]) {
    if (entry.is_array() && entry.size() == 2 && entry[0].is_number_integer() &&
        entry[0].get<int>() == socket) {
      return entry[1];
    }
  }
  throw FileError(path, "cameraData has no camera on socket " + std::to_string(socket));
}

cv::Matx33d matrix3(const json& j, const std::string& key, const std::filesystem::path& path) {
  cv::Matx33d m;
  if (!j.contains(key) || !j[key].is_array() || j[key].size() != 3) {
    throw FileError(path, key + " is not a 3x3 matrix");
  }
  for (int r = 0; r < 3; ++r) {
    const json& row = j[key][static_cast<size_t>(r)];
    if (!row.is_array() || row.size() != 3) throw FileError(path, key + " is not a 3x3 matrix");
    for (int c = 0; c < 3; ++c) m(r, c) = row[static_cast<size_t>(c)].get<double>();
  }
  return m;
}

}  // namespace

// The rig of the left and right sockets of a DepthAI calibration (public for the test).
Rig oak_rig(const std::filesystem::path& calib_path, int left_socket, int right_socket) {
  std::ifstream in(calib_path);
  if (!in) throw FileError(calib_path, "cannot open");
  json calib;
  try {
    calib = json::parse(in);
  } catch (const json::exception& e) {
    throw FileError(calib_path, std::string("not JSON: ") + e.what());
  }
  try {
    const json& l = camera_of(calib, left_socket, calib_path);
    const json& r = camera_of(calib, right_socket, calib_path);
    Rig rig;
    rig.image_size = {l.at("width").get<int>(), l.at("height").get<int>()};
    if (r.at("width").get<int>() != rig.image_size.width ||
        r.at("height").get<int>() != rig.image_size.height) {
      throw FileError(calib_path, "the two cameras have different image sizes");
    }
    rig.K1 = matrix3(l, "intrinsicMatrix", calib_path);
    rig.K2 = matrix3(r, "intrinsicMatrix", calib_path);
    const auto dist = [&](const json& c) {
      const std::vector<double> d = c.at("distortionCoeff").get<std::vector<double>>();
      if (d.size() != 14) throw FileError(calib_path, "distortionCoeff needs 14 terms");
      return cv::Mat(d, true).reshape(1, 1);
    };
    rig.D1 = dist(l);
    rig.D2 = dist(r);
    const json& ex = l.at("extrinsics");
    if (ex.at("toCameraSocket").get<int>() != right_socket) {
      throw FileError(calib_path, "the left camera's extrinsics are not towards socket " +
                                      std::to_string(right_socket));
    }
    rig.R = matrix3(ex, "rotationMatrix", calib_path);
    const json& t = ex.at("translation");
    rig.T = cv::Vec3d(t.at("x").get<double>(), t.at("y").get<double>(), t.at("z").get<double>()) *
            0.01;  // centimetres
    cv::Mat R1, R2, P1, P2, Q;
    cv::stereoRectify(rig.K1, rig.D1, rig.K2, rig.D2, rig.image_size, rig.R, rig.T, R1, R2, P1, P2,
                      Q, cv::CALIB_ZERO_DISPARITY, 0);
    rig.R1 = R1;
    rig.R2 = R2;
    rig.P1 = P1;
    rig.P2 = P2;
    rig.Q = Q;
    rig.validate();
    return rig;
  } catch (const json::exception& e) {
    throw FileError(calib_path, std::string("malformed DepthAI calibration: ") + e.what());
  }
}

int oak_command(int argc, char** argv) {
  po::options_description desc("headloc oak-import options");
  std::string left, right, calib, out;
  int first = 0, count = 10, step = 1, left_socket = 1, right_socket = 2;
  std::string ext = ".jpg";
  desc.add_options()("help,h", "show this help")("left", po::value(&left)->required(),
                                                 "left camera video (e.g. left.mp4)")(
      "right", po::value(&right)->required(), "right camera video, frame-synchronised")(
      "calib", po::value(&calib)->required(), "DepthAI calib.json")(
      "out", po::value(&out)->required(), "replay folder to write (must hold no frames)")(
      "first", po::value(&first)->default_value(0), "first frame to copy (0-based)")(
      "count", po::value(&count)->default_value(10), "frames to copy (1..100000)")(
      "step", po::value(&step)->default_value(1), "copy every step-th frame (1..1000)")(
      "format", po::value(&ext)->default_value(".jpg"), "frame files: .jpg or .png")(
      "left-socket", po::value(&left_socket)->default_value(1), "socket of the left camera")(
      "right-socket", po::value(&right_socket)->default_value(2), "socket of the right camera");
  po::variables_map vm;
  if (!parse_command_line(argc, argv, desc, vm,
                          "headloc oak-import --left L.mp4 --right R.mp4 --calib calib.json "
                          "--out DIR [--first N] [--count N] [--step K]"))
    return 0;
  require_option(first >= 0, "--first", std::to_string(first), ">= 0");
  require_option(count >= 1 && count <= 100000, "--count", std::to_string(count), "1..100000");
  require_option(step >= 1 && step <= 1000, "--step", std::to_string(step), "1..1000");
  require_option(ext == ".jpg" || ext == ".png", "--format", ext, ".jpg or .png");
  const Rig rig = oak_rig(calib, left_socket, right_socket);
  cv::VideoCapture lv(left), rv(right);
  if (!lv.isOpened()) throw FileError(left, "cannot open the video");
  if (!rv.isOpened()) throw FileError(right, "cannot open the video");
  ReplayRecorder rec(out, ext);
  write_rig(rig, std::filesystem::path(out) / "rig.yml");
  constexpr std::int64_t kFrameNs = 33'333'333;  // 30 fps, the recording's rate
  int index = 0;
  cv::Mat l, r;
  while (static_cast<int>(rec.written()) < count && lv.read(l) && rv.read(r)) {
    if (index >= first && (index - first) % step == 0) {
      if (l.size() != rig.image_size || r.size() != rig.image_size) {
        throw FileError(left, "frame size differs from the calibration's");
      }
      StereoFrame f;
      cv::cvtColor(l, f.left, cv::COLOR_BGR2GRAY);  // the cameras are mono; the decoder gives BGR
      cv::cvtColor(r, f.right, cv::COLOR_BGR2GRAY);
      f.t_left_ns = f.t_right_ns = static_cast<std::int64_t>(index) * kFrameNs;
      rec.write(f);
    }
    ++index;
  }
  std::cerr << "wrote " << rec.written() << " frames (from frame " << first << ", every " << step
            << ") to " << out << " with rig.yml: " << rig << "\n";
  return rec.written() > 0 ? 0 : 1;
}

}  // namespace headloc::app
