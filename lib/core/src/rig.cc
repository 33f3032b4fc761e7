#include "headloc/core/rig.h"

#include <cmath>
#include <ostream>
#include <sstream>

#include "headloc/core/atomic_file.h"
#include "headloc/core/error.h"

namespace headloc {
namespace {

constexpr double kOrthonormalTol = 1e-6;

template <int M, int N>
bool all_finite(const cv::Matx<double, M, N>& m) {
  for (int i = 0; i < M * N; ++i)
    if (!std::isfinite(m.val[i])) return false;
  return true;
}

bool all_finite(const cv::Mat& m) { return cv::checkRange(m, true, nullptr, -1e300, 1e300); }

template <int M, int N>
std::string str(const cv::Matx<double, M, N>& m) {
  std::ostringstream os;
  os << cv::Mat(m).reshape(1, 1);
  return os.str();
}

void check_rotation(const cv::Matx33d& r, const char* name) {
  if (!all_finite(r))
    throw Error(std::string("rig: ") + name + " has non-finite values: " + str(r));
  const cv::Matx33d should_be_eye = r.t() * r;
  const double err = cv::norm(should_be_eye - cv::Matx33d::eye(), cv::NORM_INF);
  if (err > kOrthonormalTol || cv::determinant(r) < 0)
    throw Error(std::string("rig: ") + name +
                " is not a rotation (|R^T R - I| = " + std::to_string(err) +
                ", det = " + std::to_string(cv::determinant(r)) + "): " + str(r));
}

void check_intrinsics(const cv::Matx33d& k, const char* name) {
  if (!all_finite(k))
    throw Error(std::string("rig: ") + name + " has non-finite values: " + str(k));
  if (!(k(0, 0) > 0 && k(1, 1) > 0) || k(1, 0) != 0 || k(2, 0) != 0 || k(2, 1) != 0 ||
      k(2, 2) != 1.0)
    throw Error(std::string("rig: ") + name +
                " must be [fx s cx; 0 fy cy; 0 0 1] with fx, fy > 0, got " + str(k));
}

void check_distortion(const cv::Mat& d, const char* name) {
  const int n = static_cast<int>(d.total());
  if (d.empty() || (d.rows != 1 && d.cols != 1) ||
      !(n == 4 || n == 5 || n == 8 || n == 12 || n == 14))
    throw Error(std::string("rig: ") + name + " must hold 4, 5, 8, 12 or 14 coefficients, got " +
                std::to_string(d.rows) + "x" + std::to_string(d.cols));
  if (!all_finite(d)) throw Error(std::string("rig: ") + name + " has non-finite values");
}

// The matrix under `key`, as stored (any size and depth; may be empty).
cv::Mat read_stored_mat(const cv::FileStorage& fs, const std::filesystem::path& path,
                        const char* key) {
  const cv::FileNode node = fs[key];
  if (node.empty()) throw FileError(path, std::string("missing key '") + key + "'");
  cv::Mat m;
  try {
    node >> m;
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("key '") + key + "' is not a matrix: " + e.what());
  }
  return m;
}

template <int M, int N>
cv::Matx<double, M, N> read_matx(const cv::FileStorage& fs, const std::filesystem::path& path,
                                 const char* key) {
  cv::Mat m = read_stored_mat(fs, path, key);
  if (m.rows != M || m.cols != N)
    throw FileError(path, std::string("key '") + key + "' must be " + std::to_string(M) + "x" +
                              std::to_string(N) + ", got " + std::to_string(m.rows) + "x" +
                              std::to_string(m.cols));
  m.convertTo(m, CV_64F);
  return cv::Matx<double, M, N>(m.ptr<double>());
}

cv::Mat read_mat(const cv::FileStorage& fs, const std::filesystem::path& path, const char* key) {
  cv::Mat m = read_stored_mat(fs, path, key);
  if (m.empty()) throw FileError(path, std::string("key '") + key + "' is not a matrix");
  m.convertTo(m, CV_64F);
  return m.reshape(1, 1);
}

int read_int(const cv::FileStorage& fs, const std::filesystem::path& path, const char* key) {
  const cv::FileNode node = fs[key];
  if (node.empty()) throw FileError(path, std::string("missing key '") + key + "'");
  if (!node.isInt()) throw FileError(path, std::string("key '") + key + "' must be an integer");
  return static_cast<int>(node);
}

}  // namespace

void Rig::validate() const {
  if (image_size.width <= 0 || image_size.height <= 0)
    throw Error("rig: image size must be positive, got " + std::to_string(image_size.width) + "x" +
                std::to_string(image_size.height));
  check_intrinsics(K1, "K1");
  check_intrinsics(K2, "K2");
  check_distortion(D1, "D1");
  check_distortion(D2, "D2");
  check_rotation(R, "R");
  check_rotation(R1, "R1");
  check_rotation(R2, "R2");
  if (!all_finite(cv::Matx31d(T))) throw Error("rig: T has non-finite values");
  if (cv::norm(T) <= 0) throw Error("rig: T is zero: the cameras share a centre");
  if (!all_finite(P1) || !all_finite(P2) || !all_finite(Q))
    throw Error("rig: P1, P2 or Q has non-finite values");
  if (!(P1(0, 0) > 0) || !(P1(1, 1) > 0))
    throw Error("rig: P1 must have positive focal lengths, got " + str(P1));
  if (P2(0, 3) == 0 && P2(1, 3) == 0)
    throw Error("rig: P2 has no baseline term (P2[0,3] and P2[1,3] are zero): " + str(P2));
  if (!std::isfinite(rms) || rms < 0)
    throw Error("rig: rms must be >= 0, got " + std::to_string(rms));
  if (floor_plane) {
    const cv::Vec4d& p = *floor_plane;
    const double n = std::sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]);
    if (!all_finite(cv::Matx41d(p)) || std::abs(n - 1.0) > 1e-3)
      throw Error("rig: floor_plane must be [nx ny nz d] with a unit normal, got |n| = " +
                  std::to_string(n));
  }
  if (camera_height && !(std::isfinite(*camera_height) && *camera_height > 0))
    throw Error("rig: camera_height must be > 0 metres, got " + std::to_string(*camera_height));
}

Rig make_rectified_rig(cv::Size image_size, double focal_px, cv::Point2d c, double baseline_m) {
  Rig rig;
  rig.image_size = image_size;
  rig.K1 = rig.K2 = cv::Matx33d(focal_px, 0, c.x, 0, focal_px, c.y, 0, 0, 1);
  rig.T = cv::Vec3d(-baseline_m, 0, 0);
  rig.P1 = cv::Matx34d(focal_px, 0, c.x, 0, 0, focal_px, c.y, 0, 0, 0, 1, 0);
  rig.P2 = cv::Matx34d(focal_px, 0, c.x, -focal_px * baseline_m, 0, focal_px, c.y, 0, 0, 0, 1, 0);
  rig.Q = cv::Matx44d(1, 0, 0, -c.x, 0, 1, 0, -c.y, 0, 0, 0, focal_px, 0, 0, 1.0 / baseline_m, 0);
  rig.validate();
  return rig;
}

Rig read_rig(const std::filesystem::path& path) {
  if (!std::filesystem::exists(path)) throw FileError(path, "no such rig file");
  cv::FileStorage fs;
  try {
    if (!fs.open(path.string(), cv::FileStorage::READ | cv::FileStorage::FORMAT_AUTO))
      throw FileError(path, "cannot be opened as an OpenCV FileStorage (YAML/XML) rig file");
  } catch (const cv::Exception& e) {
    throw FileError(path, std::string("not a valid OpenCV FileStorage file: ") + e.what());
  }
  Rig rig;
  rig.image_size = {read_int(fs, path, "image_width"), read_int(fs, path, "image_height")};
  rig.K1 = read_matx<3, 3>(fs, path, "K1");
  rig.D1 = read_mat(fs, path, "D1");
  rig.K2 = read_matx<3, 3>(fs, path, "K2");
  rig.D2 = read_mat(fs, path, "D2");
  rig.R = read_matx<3, 3>(fs, path, "R");
  const cv::Matx31d t = read_matx<3, 1>(fs, path, "T");
  rig.T = cv::Vec3d(t(0), t(1), t(2));
  rig.R1 = read_matx<3, 3>(fs, path, "R1");
  rig.R2 = read_matx<3, 3>(fs, path, "R2");
  rig.P1 = read_matx<3, 4>(fs, path, "P1");
  rig.P2 = read_matx<3, 4>(fs, path, "P2");
  rig.Q = read_matx<4, 4>(fs, path, "Q");
  const cv::FileNode rms = fs["rms"];
  if (rms.empty()) throw FileError(path, "missing key 'rms'");
  if (!rms.isReal() && !rms.isInt()) throw FileError(path, "key 'rms' must be a number");
  rig.rms = static_cast<double>(rms);
  if (!fs["floor_plane"].empty()) {
    const cv::Matx<double, 1, 4> p = read_matx<1, 4>(fs, path, "floor_plane");
    rig.floor_plane = cv::Vec4d(p(0), p(1), p(2), p(3));
  }
  if (!fs["camera_height"].empty()) {
    const cv::FileNode h = fs["camera_height"];
    if (!h.isReal() && !h.isInt()) throw FileError(path, "key 'camera_height' must be a number");
    rig.camera_height = static_cast<double>(h);
  }
  try {
    rig.validate();
  } catch (const Error& e) {
    throw FileError(path, e.what());
  }
  return rig;
}

void write_rig(const Rig& rig, const std::filesystem::path& path) {
  rig.validate();
  write_file_atomic(path, [&](const std::filesystem::path& tmp) {
    cv::FileStorage fs(tmp.string(), cv::FileStorage::WRITE | cv::FileStorage::FORMAT_YAML);
    if (!fs.isOpened()) throw FileError(path, "cannot be written");
    fs << "image_width" << rig.image_size.width << "image_height" << rig.image_size.height;
    fs << "K1" << cv::Mat(rig.K1) << "D1" << rig.D1 << "K2" << cv::Mat(rig.K2) << "D2" << rig.D2;
    fs << "R" << cv::Mat(rig.R) << "T" << cv::Mat(rig.T);
    fs << "R1" << cv::Mat(rig.R1) << "R2" << cv::Mat(rig.R2);
    fs << "P1" << cv::Mat(rig.P1) << "P2" << cv::Mat(rig.P2) << "Q" << cv::Mat(rig.Q);
    fs << "rms" << rig.rms;
    if (rig.floor_plane)
      fs << "floor_plane" << cv::Mat(cv::Matx<double, 1, 4>(rig.floor_plane->val));
    if (rig.camera_height) fs << "camera_height" << *rig.camera_height;
    fs.release();
  });
}

void require_image_size(const Rig& rig, cv::Size s, const std::string& what) {
  if (s != rig.image_size)
    throw Error("the rig is for " + std::to_string(rig.image_size.width) + "x" +
                std::to_string(rig.image_size.height) + " images, " + what + " is " +
                std::to_string(s.width) + "x" + std::to_string(s.height));
}

std::ostream& operator<<(std::ostream& os, const Rig& rig) {
  return os << "Rig{" << rig.image_size.width << "x" << rig.image_size.height
            << ", f = " << rig.focal_px() << " px, baseline = " << rig.baseline_m()
            << " m, rms = " << rig.rms << " px}";
}

}  // namespace headloc
