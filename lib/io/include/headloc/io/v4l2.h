// V4L2 capture: one camera (mmap streaming, MJPEG or YUYV, driver timestamps) and a stereo pair
// source that pairs the two cameras' frames by nearest timestamp within a maximum skew.
//
// Every system call goes through V4l2Syscalls so that tests can drive this code with a fake device
// (tests/io/fake_v4l2.h); real_v4l2_syscalls() is the kernel.
#pragma once

#include <poll.h>
#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "headloc/io/frame_source.h"

namespace headloc {

class V4l2Syscalls {
 public:
  virtual ~V4l2Syscalls() = default;
  virtual int open(const char* path, int flags) = 0;
  virtual int close(int fd) = 0;
  virtual int ioctl(int fd, unsigned long request, void* arg) = 0;
  virtual void* mmap(void* addr, std::size_t length, int prot, int flags, int fd, off_t offset) = 0;
  virtual int munmap(void* addr, std::size_t length) = 0;
  virtual int poll(struct pollfd* fds, nfds_t nfds, int timeout_ms) = 0;
};

// The kernel's calls (stateless; shared).
std::shared_ptr<V4l2Syscalls> real_v4l2_syscalls();

enum class PixelFormat { kMjpeg, kYuyv };

struct V4l2Options {
  int width = 640;   // pixels, > 0
  int height = 480;  // pixels, > 0
  double fps = 30;   // requested frame rate, (0, 240]; drivers may round it
  PixelFormat format = PixelFormat::kMjpeg;
  int buffers = 4;  // mmap buffers, [2, 32]
  void validate() const;
};

struct CapturedImage {
  cv::Mat bgr;                 // decoded 8-bit BGR; empty when damaged
  std::string damage;          // why the frame is unusable (flagged by the driver, did not decode)
  std::int64_t t_ns = 0;       // driver timestamp (CLOCK_MONOTONIC), ns
  std::uint32_t sequence = 0;  // driver sequence number
};

// One V4L2 camera, streaming from construction to destruction.
class V4l2Camera {
 public:
  // Opens, checks capabilities, sets the format and rate, maps the buffers and starts streaming.
  // Throws Error naming the device: missing ("no such device; is the camera plugged in?"), not a
  // capture device, format refused, buffers not mappable.
  V4l2Camera(const std::string& device, V4l2Options options,
             std::shared_ptr<V4l2Syscalls> sys = real_v4l2_syscalls());
  ~V4l2Camera();
  V4l2Camera(const V4l2Camera&) = delete;
  V4l2Camera& operator=(const V4l2Camera&) = delete;

  enum class Grab { kImage, kNone, kLost };
  struct GrabResult {
    Grab status = Grab::kNone;
    CapturedImage image;
    std::string message;  // why, when kLost
  };
  // Dequeues one ready buffer without waiting (poll first, see fd()). A buffer the driver flags
  // V4L2_BUF_FLAG_ERROR, an MJPEG frame that does not decode intact (decode_image) or a short
  // YUYV buffer is still kImage, with image.bgr empty and image.damage saying why (counted in
  // decode_failures()).
  GrabResult grab();
  int fd() const { return fd_; }
  const std::string& device() const { return device_; }
  std::uint64_t driver_dropped() const { return driver_dropped_; }
  std::uint64_t decode_failures() const { return decode_failures_; }  // damaged frames

 private:
  struct Buffer {
    void* start = nullptr;
    std::size_t length = 0;
  };
  void fail(const std::string& what, int err);
  void release();

  std::string device_;
  V4l2Options options_;
  std::shared_ptr<V4l2Syscalls> sys_;
  int fd_ = -1;
  std::vector<Buffer> buffers_;
  bool streaming_ = false;
  std::optional<std::uint32_t> last_sequence_;
  std::uint64_t driver_dropped_ = 0;
  std::uint64_t decode_failures_ = 0;
};

struct V4l2PairOptions {
  V4l2Options camera;
  double max_skew_ms = 10;  // largest |t_left - t_right| of a pair, ms, [0, 1000]
  void validate() const;
};

// Two cameras as a FrameSource. A frame waits for a partner; when both sides hold one and they
// are too far apart, the older is discarded (counted as unpaired) and the newer waits. A damaged
// frame (V4l2Camera::grab) is delivered at once as a pair with StereoFrame::damage set, taking the
// other camera's waiting frame of the same moment with it: the monitor faults on it.
class V4l2PairSource : public FrameSource {
 public:
  V4l2PairSource(const std::string& left_device, const std::string& right_device,
                 V4l2PairOptions options = {},
                 std::shared_ptr<V4l2Syscalls> sys = real_v4l2_syscalls());
  FrameRead read(std::chrono::milliseconds timeout) override;
  SourceStats stats() const override;
  std::string describe() const override;
  // Stops streaming and closes both devices (read() is kLost after it; stats stay).
  void close() override;

 private:
  // Delivers pending_[side] (damaged) with the other side's frame of the same moment, if any.
  FrameRead damaged_pair(int side);

  V4l2PairOptions options_;
  std::shared_ptr<V4l2Syscalls> sys_;
  std::string devices_[2];
  std::uint64_t closed_driver_dropped_ = 0;
  std::unique_ptr<V4l2Camera> cameras_[2];
  std::optional<CapturedImage> pending_[2];
  SourceStats stats_;
};

}  // namespace headloc
