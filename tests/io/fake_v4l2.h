// A fake V4L2 device behind V4l2Syscalls: it answers the ioctls the capture code uses
// (QUERYCAP, S_FMT, S_PARM, REQBUFS, QUERYBUF, QBUF, DQBUF, STREAMON, STREAMOFF), hands out
// buffers from its own memory for mmap, and delivers frames the test pushes, with the driver
// timestamp and sequence number the test chooses. It can be unplugged.
#pragma once

#include <fcntl.h>
#include <linux/videodev2.h>
#include <sys/mman.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <deque>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "headloc/io/v4l2.h"

namespace headloc::testing_v4l2 {

struct FakeFrame {
  std::vector<std::uint8_t> bytes;
  std::int64_t t_ns = 0;
  std::uint32_t sequence = 0;
  std::uint32_t flags = 0;  // extra v4l2_buffer flags the driver sets (V4L2_BUF_FLAG_ERROR)
};

struct FakeCamera {
  std::uint32_t pixelformat = V4L2_PIX_FMT_MJPEG;  // what the driver supports
  std::uint32_t width = 640, height = 480;
  bool capture = true;            // V4L2_CAP_VIDEO_CAPTURE
  std::deque<FakeFrame> pending;  // frames not yet dequeued
  std::vector<std::vector<std::uint8_t>> buffers;
  std::deque<std::uint32_t> queued;  // buffer indices owned by the driver
  bool streaming = false, unplugged = false;
  int opens = 0;
};

class FakeV4l2 : public V4l2Syscalls {
 public:
  FakeCamera& add(const std::string& path) { return cameras_[path]; }
  FakeCamera& camera(const std::string& path) { return cameras_.at(path); }
  void push(const std::string& path, FakeFrame f) {
    std::lock_guard<std::mutex> lock(mutex_);
    cameras_.at(path).pending.push_back(std::move(f));
  }
  int open_fds() {
    std::lock_guard<std::mutex> lock(mutex_);
    return static_cast<int>(fds_.size());
  }
  int opens(const std::string& path) {
    std::lock_guard<std::mutex> lock(mutex_);
    return cameras_.at(path).opens;
  }
  // Unplugs (every call on its descriptors fails with ENODEV, poll says POLLERR) or replugs (a
  // fresh device: no frames or buffers left from before). Safe while another thread captures.
  void set_unplugged(const std::string& path, bool unplugged) {
    std::lock_guard<std::mutex> lock(mutex_);
    FakeCamera& c = cameras_.at(path);
    c.unplugged = unplugged;
    if (!unplugged) {
      c.pending.clear();
      c.queued.clear();
      c.streaming = false;
    }
  }

  int open(const char* path, int) override {
    std::lock_guard<std::mutex> lock(mutex_);
    const auto it = cameras_.find(path);
    if (it == cameras_.end()) {
      errno = ENOENT;
      return -1;
    }
    it->second.opens++;
    const int fd = next_fd_++;
    fds_[fd] = path;
    return fd;
  }
  int close(int fd) override {
    std::lock_guard<std::mutex> lock(mutex_);
    return fds_.erase(fd) ? 0 : -1;
  }
  int ioctl(int fd, unsigned long request, void* arg) override {
    std::lock_guard<std::mutex> lock(mutex_);
    FakeCamera& c = cameras_.at(fds_.at(fd));
    if (c.unplugged) {
      errno = ENODEV;
      return -1;
    }
    switch (request) {
      case VIDIOC_QUERYCAP: {
        auto* cap = static_cast<v4l2_capability*>(arg);
        std::memset(cap, 0, sizeof(*cap));
        cap->capabilities = (c.capture ? V4L2_CAP_VIDEO_CAPTURE : 0) | V4L2_CAP_STREAMING;
        return 0;
      }
      case VIDIOC_S_FMT: {
        auto* f = static_cast<v4l2_format*>(arg);
        f->fmt.pix.pixelformat = c.pixelformat;  // the driver may substitute its own
        f->fmt.pix.width = c.width;
        f->fmt.pix.height = c.height;
        return 0;
      }
      case VIDIOC_S_PARM:
        return 0;
      case VIDIOC_REQBUFS: {
        auto* r = static_cast<v4l2_requestbuffers*>(arg);
        c.buffers.assign(r->count, std::vector<std::uint8_t>(c.width * c.height * 2 + 4096));
        return 0;
      }
      case VIDIOC_QUERYBUF: {
        auto* b = static_cast<v4l2_buffer*>(arg);
        b->length = static_cast<std::uint32_t>(c.buffers.at(b->index).size());
        b->m.offset = b->index * 4096u;
        return 0;
      }
      case VIDIOC_QBUF:
        c.queued.push_back(static_cast<v4l2_buffer*>(arg)->index);
        return 0;
      case VIDIOC_STREAMON:
        c.streaming = true;
        return 0;
      case VIDIOC_STREAMOFF:
        c.streaming = false;
        return 0;
      case VIDIOC_DQBUF: {
        if (!c.streaming || c.pending.empty() || c.queued.empty()) {
          errno = EAGAIN;
          return -1;
        }
        auto* b = static_cast<v4l2_buffer*>(arg);
        const std::uint32_t index = c.queued.front();
        c.queued.pop_front();
        FakeFrame f = std::move(c.pending.front());
        c.pending.pop_front();
        std::memcpy(c.buffers[index].data(), f.bytes.data(),
                    std::min(f.bytes.size(), c.buffers[index].size()));
        b->index = index;
        b->bytesused = static_cast<std::uint32_t>(f.bytes.size());
        b->sequence = f.sequence;
        b->flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | f.flags;
        b->timestamp.tv_sec = f.t_ns / 1000000000;
        b->timestamp.tv_usec = (f.t_ns % 1000000000) / 1000;
        return 0;
      }
      default:
        errno = EINVAL;
        return -1;
    }
  }
  void* mmap(void*, std::size_t, int, int, int fd, off_t offset) override {
    std::lock_guard<std::mutex> lock(mutex_);
    FakeCamera& c = cameras_.at(fds_.at(fd));
    return c.buffers.at(static_cast<std::size_t>(offset) / 4096).data();
  }
  int munmap(void*, std::size_t) override { return 0; }
  int poll(struct pollfd* fds, nfds_t n, int timeout_ms) override {
    int ready = 0;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      for (nfds_t i = 0; i < n; ++i) {
        const FakeCamera& c = cameras_.at(fds_.at(fds[i].fd));
        fds[i].revents = 0;
        if (c.unplugged)
          fds[i].revents = POLLERR;
        else if (!c.pending.empty() && (fds[i].events & POLLIN))
          fds[i].revents = POLLIN;
        if (fds[i].revents) ++ready;
      }
    }
    // Nothing ready: wait a little (not the whole timeout: frames pushed meanwhile are seen at
    // the caller's next poll), so that a capture thread does not spin.
    if (ready == 0 && timeout_ms > 0)
      std::this_thread::sleep_for(std::chrono::milliseconds(std::min(timeout_ms, 2)));
    return ready;
  }

 private:
  std::mutex mutex_;
  std::map<std::string, FakeCamera> cameras_;
  std::map<int, std::string> fds_;
  int next_fd_ = 100;
};

}  // namespace headloc::testing_v4l2
