#include "headloc/calib/report.h"

#include <fstream>
#include <sstream>

#include <nlohmann/json.hpp>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

using nlohmann::json;

template <int M, int N>
json matx(const cv::Matx<double, M, N>& m) {
  return json(std::vector<double>(m.val, m.val + M * N));
}

template <int M, int N>
cv::Matx<double, M, N> to_matx(const json& j, const char* key) {
  const auto v = j.at(key).get<std::vector<double>>();
  if (v.size() != static_cast<size_t>(M * N))
    throw Error(std::string("key '") + key + "' must hold " + std::to_string(M * N) +
                " numbers, got " + std::to_string(v.size()));
  return cv::Matx<double, M, N>(v.data());
}

json camera_uncertainty(const CameraUncertainty& u) {
  return {{"fx", u.fx},
          {"fy", u.fy},
          {"cx", u.cx},
          {"cy", u.cy},
          {"distortion", std::vector<double>(u.distortion.begin(), u.distortion.end())}};
}

CameraUncertainty camera_uncertainty(const json& j) {
  CameraUncertainty u;
  u.fx = j.at("fx").get<double>();
  u.fy = j.at("fy").get<double>();
  u.cx = j.at("cx").get<double>();
  u.cy = j.at("cy").get<double>();
  const auto d = j.at("distortion").get<std::vector<double>>();
  if (d.size() != u.distortion.size()) throw Error("uncertainty distortion must hold 5 numbers");
  std::copy(d.begin(), d.end(), u.distortion.begin());
  return u;
}

json vec3(const cv::Vec3d& v) { return json(std::vector<double>{v[0], v[1], v[2]}); }
cv::Vec3d vec3(const json& j) {
  const auto v = j.get<std::vector<double>>();
  if (v.size() != 3) throw Error("expected 3 numbers, got " + std::to_string(v.size()));
  return {v[0], v[1], v[2]};
}

}  // namespace

std::string report_to_json(const CalibrationReport& r) {
  json j;
  j["board"] = {{"cols", r.board.cols}, {"rows", r.board.rows}, {"square_m", r.board.square_m}};
  j["image_size"] = {r.image_size.width, r.image_size.height};
  j["stereo_rms_px"] = r.stereo_rms_px;
  j["left_rms_px"] = r.left_rms_px;
  j["right_rms_px"] = r.right_rms_px;
  j["initial_rms_px"] = {{"left", r.initial_left_rms_px}, {"right", r.initial_right_rms_px}};
  j["baseline_m"] = r.baseline_m;
  j["K1"] = matx(r.K1);
  j["K2"] = matx(r.K2);
  j["D1"] = r.D1;
  j["D2"] = r.D2;
  j["R"] = matx(r.R);
  j["T"] = vec3(r.T);
  json views = json::array();
  for (const auto& v : r.views)
    views.push_back({{"index", v.index},
                     {"left", v.left},
                     {"right", v.right},
                     {"used", v.used},
                     {"rms_px", v.rms_px},
                     {"left_rms_px", v.left_rms_px},
                     {"right_rms_px", v.right_rms_px},
                     {"max_px", v.max_px},
                     {"mono_rms_px", v.mono_rms_px},
                     {"reason", v.reason}});
  j["views"] = views;
  json skipped = json::array();
  for (const auto& s : r.skipped)
    skipped.push_back(
        {{"index", s.index}, {"left", s.left}, {"right", s.right}, {"reason", s.reason}});
  j["skipped"] = skipped;
  if (r.uncertainty) {
    const auto& u = *r.uncertainty;
    j["uncertainty"] = {{"left", camera_uncertainty(u.left)},
                        {"right", camera_uncertainty(u.right)},
                        {"rotation_rad", vec3(u.rotation_rad)},
                        {"translation_m", vec3(u.translation_m)},
                        {"baseline_m", u.baseline_m}};
  } else {
    j["uncertainty"] = nullptr;
  }
  j["rectification"] = {{"method", r.rectification_method},
                        {"epipolar_rms_px", r.epipolar.rms_px},
                        {"epipolar_max_px", r.epipolar.max_px},
                        {"epipolar_mean_px", r.epipolar.mean_px},
                        {"points", r.epipolar.points},
                        {"valid_fraction", {r.rectified_valid.left, r.rectified_valid.right}}};
  j["timing_ms"] = {{"detect", r.detect_ms},
                    {"initial", r.initial_ms},
                    {"refine", r.refine_ms},
                    {"covariance", r.covariance_ms},
                    {"total", r.total_ms}};
  j["solver"] = {{"rounds", r.rounds}, {"iterations", r.iterations}};
  return j.dump(2) + "\n";
}

namespace {

// Throws Error("not a calibration report: ...").
CalibrationReport parse_report(const std::string& text) {
  CalibrationReport r;
  try {
    const json j = json::parse(text);
    const json& b = j.at("board");
    r.board.cols = b.at("cols").get<int>();
    r.board.rows = b.at("rows").get<int>();
    r.board.square_m = b.at("square_m").get<double>();
    const auto size = j.at("image_size").get<std::vector<int>>();
    if (size.size() != 2) throw Error("image_size must be [width, height]");
    r.image_size = {size[0], size[1]};
    r.stereo_rms_px = j.at("stereo_rms_px").get<double>();
    r.left_rms_px = j.at("left_rms_px").get<double>();
    r.right_rms_px = j.at("right_rms_px").get<double>();
    r.initial_left_rms_px = j.at("initial_rms_px").at("left").get<double>();
    r.initial_right_rms_px = j.at("initial_rms_px").at("right").get<double>();
    r.baseline_m = j.at("baseline_m").get<double>();
    r.K1 = to_matx<3, 3>(j, "K1");
    r.K2 = to_matx<3, 3>(j, "K2");
    r.R = to_matx<3, 3>(j, "R");
    r.D1 = j.at("D1").get<std::vector<double>>();
    r.D2 = j.at("D2").get<std::vector<double>>();
    r.T = vec3(j.at("T"));
    for (const json& v : j.at("views")) {
      ReportView rv;
      rv.index = v.at("index").get<long>();
      rv.left = v.at("left").get<std::string>();
      rv.right = v.at("right").get<std::string>();
      rv.used = v.at("used").get<bool>();
      rv.rms_px = v.at("rms_px").get<double>();
      rv.left_rms_px = v.at("left_rms_px").get<double>();
      rv.right_rms_px = v.at("right_rms_px").get<double>();
      rv.max_px = v.at("max_px").get<double>();
      rv.mono_rms_px = v.at("mono_rms_px").get<double>();
      rv.reason = v.at("reason").get<std::string>();
      r.views.push_back(rv);
    }
    for (const json& s : j.at("skipped"))
      r.skipped.push_back({s.at("index").get<long>(), s.at("left").get<std::string>(),
                           s.at("right").get<std::string>(), s.at("reason").get<std::string>()});
    const json& u = j.at("uncertainty");
    if (!u.is_null()) {
      StereoUncertainty su;
      su.left = camera_uncertainty(u.at("left"));
      su.right = camera_uncertainty(u.at("right"));
      su.rotation_rad = vec3(u.at("rotation_rad"));
      su.translation_m = vec3(u.at("translation_m"));
      su.baseline_m = u.at("baseline_m").get<double>();
      r.uncertainty = su;
    }
    const json& rect = j.at("rectification");
    r.rectification_method = rect.at("method").get<std::string>();
    r.epipolar.rms_px = rect.at("epipolar_rms_px").get<double>();
    r.epipolar.max_px = rect.at("epipolar_max_px").get<double>();
    r.epipolar.mean_px = rect.at("epipolar_mean_px").get<double>();
    r.epipolar.points = rect.at("points").get<int>();
    const auto valid = rect.at("valid_fraction").get<std::vector<double>>();
    if (valid.size() != 2) throw Error("valid_fraction must be [left, right]");
    r.rectified_valid = {valid[0], valid[1]};
    const json& t = j.at("timing_ms");
    r.detect_ms = t.at("detect").get<double>();
    r.initial_ms = t.at("initial").get<double>();
    r.refine_ms = t.at("refine").get<double>();
    r.covariance_ms = t.at("covariance").get<double>();
    r.total_ms = t.at("total").get<double>();
    r.rounds = j.at("solver").at("rounds").get<int>();
    r.iterations = j.at("solver").at("iterations").get<int>();
  } catch (const json::exception& e) {
    throw Error(std::string("not a calibration report: ") + e.what());
  } catch (const Error& e) {
    throw Error(std::string("not a calibration report: ") + e.what());
  }
  return r;
}

}  // namespace

CalibrationReport report_from_json(const std::string& text, const std::string& what) {
  try {
    return parse_report(text);
  } catch (const Error& e) {
    throw Error(what + ": " + e.what());
  }
}

void write_report(const CalibrationReport& report, const std::filesystem::path& path) {
  write_text_atomic(path, report_to_json(report));
}

CalibrationReport read_report(const std::filesystem::path& path) {
  std::ifstream in(path);
  if (!in) throw FileError(path, "cannot be opened");
  std::ostringstream ss;
  ss << in.rdbuf();
  try {
    return parse_report(ss.str());
  } catch (const Error& e) {
    throw FileError(path, e.what());
  }
}

}  // namespace headloc
