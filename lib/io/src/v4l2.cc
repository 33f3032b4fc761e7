#include "headloc/io/v4l2.h"

#include <fcntl.h>
#include <linux/videodev2.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "headloc/core/error.h"
#include "headloc/core/image_io.h"

namespace headloc {

namespace {

class RealSyscalls : public V4l2Syscalls {
 public:
  int open(const char* path, int flags) override { return ::open(path, flags); }
  int close(int fd) override { return ::close(fd); }
  int ioctl(int fd, unsigned long request, void* arg) override {
    int r;
    do {
      r = ::ioctl(fd, request, arg);
    } while (r == -1 && errno == EINTR);
    return r;
  }
  void* mmap(void* addr, std::size_t length, int prot, int flags, int fd, off_t offset) override {
    return ::mmap(addr, length, prot, flags, fd, offset);
  }
  int munmap(void* addr, std::size_t length) override { return ::munmap(addr, length); }
  int poll(struct pollfd* fds, nfds_t nfds, int timeout_ms) override {
    return ::poll(fds, nfds, timeout_ms);
  }
};

std::uint32_t fourcc(PixelFormat f) {
  return f == PixelFormat::kMjpeg ? V4L2_PIX_FMT_MJPEG : V4L2_PIX_FMT_YUYV;
}

std::string fourcc_name(std::uint32_t v) {
  std::string s(4, ' ');
  for (int i = 0; i < 4; ++i) s[i] = static_cast<char>((v >> (8 * i)) & 0xff);
  return s;
}

}  // namespace

std::shared_ptr<V4l2Syscalls> real_v4l2_syscalls() { return std::make_shared<RealSyscalls>(); }

void V4l2Options::validate() const {
  require_option(width > 0 && width <= 8192, "camera.width", std::to_string(width),
                 "1 to 8192 pixels");
  require_option(height > 0 && height <= 8192, "camera.height", std::to_string(height),
                 "1 to 8192 pixels");
  require_option(std::isfinite(fps) && fps > 0 && fps <= 240, "camera.fps", std::to_string(fps),
                 "(0, 240] frames per second");
  require_option(buffers >= 2 && buffers <= 32, "camera.buffers", std::to_string(buffers),
                 "2 to 32");
}

void V4l2PairOptions::validate() const {
  camera.validate();
  require_option(std::isfinite(max_skew_ms) && max_skew_ms >= 0 && max_skew_ms <= 1000,
                 "max_skew_ms", std::to_string(max_skew_ms), "0 to 1000 ms");
}

void V4l2Camera::fail(const std::string& what, int err) {
  const std::string message = device_ + ": " + what + ": " + std::strerror(err);
  release();
  throw Error(message);
}

V4l2Camera::V4l2Camera(const std::string& device, V4l2Options options,
                       std::shared_ptr<V4l2Syscalls> sys)
    : device_(device), options_(options), sys_(std::move(sys)) {
  options_.validate();
  fd_ = sys_->open(device.c_str(), O_RDWR | O_NONBLOCK);
  if (fd_ < 0) {
    const int err = errno;
    if (err == ENOENT || err == ENODEV || err == ENXIO)
      throw Error(device + ": no such video device (" + std::strerror(err) +
                  "); is the camera plugged in? `ls /dev/video*` lists the devices present");
    if (err == EACCES || err == EPERM)
      throw Error(device + ": permission denied; add the user to the 'video' group");
    throw Error(device + ": cannot open: " + std::strerror(err));
  }
  v4l2_capability cap{};
  if (sys_->ioctl(fd_, VIDIOC_QUERYCAP, &cap) < 0)
    fail("not a V4L2 device (VIDIOC_QUERYCAP)", errno);
  const std::uint32_t caps =
      (cap.capabilities & V4L2_CAP_DEVICE_CAPS) ? cap.device_caps : cap.capabilities;
  if (!(caps & V4L2_CAP_VIDEO_CAPTURE)) {
    release();
    throw Error(device + ": not a video capture device");
  }
  if (!(caps & V4L2_CAP_STREAMING)) {
    release();
    throw Error(device + ": does not support streaming I/O");
  }
  v4l2_format fmt{};
  fmt.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  fmt.fmt.pix.width = static_cast<std::uint32_t>(options_.width);
  fmt.fmt.pix.height = static_cast<std::uint32_t>(options_.height);
  fmt.fmt.pix.pixelformat = fourcc(options_.format);
  fmt.fmt.pix.field = V4L2_FIELD_ANY;
  if (sys_->ioctl(fd_, VIDIOC_S_FMT, &fmt) < 0) fail("format refused (VIDIOC_S_FMT)", errno);
  if (fmt.fmt.pix.pixelformat != fourcc(options_.format) ||
      fmt.fmt.pix.width != static_cast<std::uint32_t>(options_.width) ||
      fmt.fmt.pix.height != static_cast<std::uint32_t>(options_.height)) {
    std::ostringstream os;
    os << device << ": asked for " << options_.width << "x" << options_.height << " "
       << fourcc_name(fourcc(options_.format)) << ", the driver offers " << fmt.fmt.pix.width << "x"
       << fmt.fmt.pix.height << " " << fourcc_name(fmt.fmt.pix.pixelformat)
       << " (v4l2-ctl --list-formats-ext shows what it supports)";
    release();
    throw Error(os.str());
  }
  v4l2_streamparm parm{};
  parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  parm.parm.capture.timeperframe.numerator = 1000;
  parm.parm.capture.timeperframe.denominator = static_cast<std::uint32_t>(options_.fps * 1000);
  sys_->ioctl(fd_, VIDIOC_S_PARM, &parm);  // best effort: not every driver sets the rate

  v4l2_requestbuffers req{};
  req.count = static_cast<std::uint32_t>(options_.buffers);
  req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  req.memory = V4L2_MEMORY_MMAP;
  if (sys_->ioctl(fd_, VIDIOC_REQBUFS, &req) < 0)
    fail("cannot request buffers (VIDIOC_REQBUFS)", errno);
  if (req.count < 2) {
    release();
    throw Error(device + ": the driver granted " + std::to_string(req.count) +
                " buffers; at least 2 are needed");
  }
  for (std::uint32_t i = 0; i < req.count; ++i) {
    v4l2_buffer buf{};
    buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    buf.memory = V4L2_MEMORY_MMAP;
    buf.index = i;
    if (sys_->ioctl(fd_, VIDIOC_QUERYBUF, &buf) < 0) fail("VIDIOC_QUERYBUF", errno);
    void* p = sys_->mmap(nullptr, buf.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_,
                         static_cast<off_t>(buf.m.offset));
    if (p == MAP_FAILED) fail("cannot map buffer " + std::to_string(i), errno);
    buffers_.push_back({p, buf.length});
    if (sys_->ioctl(fd_, VIDIOC_QBUF, &buf) < 0) fail("VIDIOC_QBUF", errno);
  }
  int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  if (sys_->ioctl(fd_, VIDIOC_STREAMON, &type) < 0)
    fail("cannot start streaming (VIDIOC_STREAMON)", errno);
  streaming_ = true;
}

void V4l2Camera::release() {
  if (fd_ < 0) return;
  if (streaming_) {
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    sys_->ioctl(fd_, VIDIOC_STREAMOFF, &type);
    streaming_ = false;
  }
  for (const Buffer& b : buffers_) sys_->munmap(b.start, b.length);
  buffers_.clear();
  sys_->close(fd_);
  fd_ = -1;
}

V4l2Camera::~V4l2Camera() { release(); }

V4l2Camera::GrabResult V4l2Camera::grab() {
  GrabResult out;
  v4l2_buffer buf{};
  buf.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
  buf.memory = V4L2_MEMORY_MMAP;
  if (sys_->ioctl(fd_, VIDIOC_DQBUF, &buf) < 0) {
    const int err = errno;
    if (err == EAGAIN) return out;
    out.status = Grab::kLost;
    out.message = device_ + ": capture failed (VIDIOC_DQBUF): " + std::strerror(err);
    return out;
  }
  if (buf.index >= buffers_.size()) {
    out.status = Grab::kLost;
    out.message = device_ + ": driver returned buffer " + std::to_string(buf.index);
    return out;
  }
  if (last_sequence_ && buf.sequence > *last_sequence_ + 1)
    driver_dropped_ += buf.sequence - *last_sequence_ - 1;
  last_sequence_ = buf.sequence;
  const auto* data = static_cast<const std::uint8_t*>(buffers_[buf.index].start);
  const std::size_t bytes = std::min<std::size_t>(buf.bytesused, buffers_[buf.index].length);
  const std::string frame = device_ + ": frame " + std::to_string(buf.sequence);
  cv::Mat bgr;
  std::string damage;
  if (buf.flags & V4L2_BUF_FLAG_ERROR) {
    // The driver says the data is damaged (a lost USB packet): never decoded, never used.
    damage = frame + " flagged as damaged by the driver (V4L2_BUF_FLAG_ERROR)";
  } else if (options_.format == PixelFormat::kMjpeg) {
    DecodedImage d = decode_image({data, bytes}, ImageMode::kColor);
    if (d.error.empty())
      bgr = std::move(d.image);
    else
      damage = frame + " did not decode: " + d.error;
  } else if (bytes >= static_cast<std::size_t>(options_.width) * options_.height * 2) {
    const cv::Mat yuyv(options_.height, options_.width, CV_8UC2, const_cast<std::uint8_t*>(data));
    cv::cvtColor(yuyv, bgr, cv::COLOR_YUV2BGR_YUYV);
  } else {
    damage = frame + " is short: " + std::to_string(bytes) + " bytes, a " +
             std::to_string(options_.width) + "x" + std::to_string(options_.height) +
             " YUYV image has " + std::to_string(options_.width * options_.height * 2);
  }
  if (damage.empty() && (bgr.cols != options_.width || bgr.rows != options_.height)) {
    damage = frame + " decoded to " + std::to_string(bgr.cols) + "x" + std::to_string(bgr.rows) +
             ", expected " + std::to_string(options_.width) + "x" + std::to_string(options_.height);
    bgr.release();
  }
  const bool monotonic =
      (buf.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
  out.image.t_ns = monotonic ? static_cast<std::int64_t>(buf.timestamp.tv_sec) * 1000000000LL +
                                   static_cast<std::int64_t>(buf.timestamp.tv_usec) * 1000LL
                             : steady_now_ns();
  out.image.sequence = buf.sequence;
  if (sys_->ioctl(fd_, VIDIOC_QBUF, &buf) < 0) {
    out.status = Grab::kLost;
    out.message = device_ + ": cannot requeue a buffer (VIDIOC_QBUF): " + std::strerror(errno);
    return out;
  }
  // A damaged frame is an image too (empty, with the damage named): the pair source delivers it
  // so that the monitor goes to FAULT for it rather than skipping it unseen.
  if (!damage.empty()) ++decode_failures_;
  out.image.bgr = bgr;
  out.image.damage = damage;
  out.status = Grab::kImage;
  return out;
}

V4l2PairSource::V4l2PairSource(const std::string& left_device, const std::string& right_device,
                               V4l2PairOptions options, std::shared_ptr<V4l2Syscalls> sys)
    : options_(options), sys_(sys), devices_{left_device, right_device} {
  options_.validate();
  cameras_[0] = std::make_unique<V4l2Camera>(left_device, options_.camera, sys);
  cameras_[1] = std::make_unique<V4l2Camera>(right_device, options_.camera, sys);
}

SourceStats V4l2PairSource::stats() const {
  SourceStats s = stats_;
  s.driver_dropped = closed_driver_dropped_;
  for (const auto& c : cameras_)
    if (c) s.driver_dropped += c->driver_dropped();
  return s;
}

void V4l2PairSource::close() {
  for (auto& c : cameras_) {
    if (c) closed_driver_dropped_ += c->driver_dropped();
    c.reset();
  }
  pending_[0].reset();
  pending_[1].reset();
}

std::string V4l2PairSource::describe() const {
  std::ostringstream os;
  os << "V4L2 pair " << devices_[0] << " + " << devices_[1] << " (" << options_.camera.width << "x"
     << options_.camera.height << " "
     << (options_.camera.format == PixelFormat::kMjpeg ? "MJPEG" : "YUYV") << " @ "
     << options_.camera.fps << " fps, max skew " << options_.max_skew_ms << " ms)";
  return os.str();
}

FrameRead V4l2PairSource::damaged_pair(int side) {
  FrameRead out;
  out.status = ReadStatus::kFrame;
  CapturedImage images[2];
  bool present[2] = {false, false};
  images[side] = std::move(*pending_[side]);
  present[side] = true;
  pending_[side].reset();
  // The other camera's frame of the same moment, if it is waiting, goes with it (else it would
  // pair with the next frame, or be discarded as unpaired).
  const int other = 1 - side;
  const auto max_skew_ns = static_cast<std::int64_t>(options_.max_skew_ms * 1e6);
  if (pending_[other] && std::abs(pending_[other]->t_ns - images[side].t_ns) <= max_skew_ns) {
    images[other] = std::move(*pending_[other]);
    present[other] = true;
    pending_[other].reset();
  }
  for (int s = 0; s < 2; ++s) {
    if (!present[s] || images[s].damage.empty()) continue;
    if (!out.frame.damage.empty()) out.frame.damage += "; ";
    out.frame.damage += (s == 0 ? "left camera " : "right camera ") + images[s].damage;
  }
  out.frame.left = images[0].bgr;
  out.frame.right = images[1].bgr;
  out.frame.t_left_ns = present[0] ? images[0].t_ns : images[side].t_ns;
  out.frame.t_right_ns = present[1] ? images[1].t_ns : images[side].t_ns;
  out.frame.sequence = stats_.delivered;
  out.frame.name = std::to_string(stats_.delivered);
  ++stats_.delivered;
  return out;
}

FrameRead V4l2PairSource::read(std::chrono::milliseconds timeout) {
  FrameRead out;
  if (!cameras_[0] || !cameras_[1]) {
    out.status = ReadStatus::kLost;
    out.message = devices_[0] + " + " + devices_[1] + ": closed";
    return out;
  }
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  const auto max_skew_ns = static_cast<std::int64_t>(options_.max_skew_ms * 1e6);
  while (true) {
    // A damaged frame goes out at once (it is never discarded as unpaired or stale).
    for (int side = 0; side < 2; ++side)
      if (pending_[side] && !pending_[side]->damage.empty()) return damaged_pair(side);
    if (pending_[0] && pending_[1]) {
      const std::int64_t skew = pending_[0]->t_ns - pending_[1]->t_ns;
      if (std::abs(skew) <= max_skew_ns) {
        out.status = ReadStatus::kFrame;
        out.frame.left = pending_[0]->bgr;
        out.frame.right = pending_[1]->bgr;
        out.frame.t_left_ns = pending_[0]->t_ns;
        out.frame.t_right_ns = pending_[1]->t_ns;
        out.frame.sequence = stats_.delivered;
        out.frame.name = std::to_string(stats_.delivered);
        pending_[0].reset();
        pending_[1].reset();
        ++stats_.delivered;
        return out;
      }
      pending_[skew < 0 ? 0 : 1].reset();  // the older cannot pair any more
      ++stats_.unpaired;
    }
    const auto now = std::chrono::steady_clock::now();
    if (now >= deadline) return out;  // kTimeout
    // Only the side still waiting for a frame is read: a pending frame keeps its place until it
    // pairs or is found too old.
    pollfd fds[2] = {{cameras_[0]->fd(), static_cast<short>(pending_[0] ? 0 : POLLIN), 0},
                     {cameras_[1]->fd(), static_cast<short>(pending_[1] ? 0 : POLLIN), 0}};
    const int wait_ms =
        static_cast<int>(std::chrono::ceil<std::chrono::milliseconds>(deadline - now).count());
    const int ready = sys_->poll(fds, 2, wait_ms);
    if (ready < 0 && errno != EINTR) {
      out.status = ReadStatus::kLost;
      out.message = std::string("poll on the cameras failed: ") + std::strerror(errno);
      return out;
    }
    for (int side = 0; side < 2; ++side) {
      if (ready <= 0) break;
      if (pending_[side] || !(fds[side].revents & (POLLIN | POLLERR | POLLHUP | POLLNVAL)))
        continue;
      V4l2Camera::GrabResult g = cameras_[side]->grab();
      if (g.status == V4l2Camera::Grab::kLost ||
          (fds[side].revents & (POLLERR | POLLHUP | POLLNVAL) &&
           g.status == V4l2Camera::Grab::kNone && g.message.empty())) {
        out.status = ReadStatus::kLost;
        out.message = (side == 0 ? "left camera " : "right camera ") +
                      (g.message.empty() ? cameras_[side]->device() + ": device error or unplugged"
                                         : g.message);
        return out;
      }
      if (g.status != V4l2Camera::Grab::kImage) continue;
      pending_[side] = std::move(g.image);
    }
  }
  return out;
}

}  // namespace headloc
