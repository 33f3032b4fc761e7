// The capture side of the run loop (runner.h): one thread that alone calls the frame source,
// hands each pair to the processing thread through a one-slot Mailbox, and reopens a lost source
// with backoff (reopen_min_s doubling to reopen_max_s; only kGoodFrames frames in a row after a
// recovery start the backoff from the minimum again). What it sees of the source (lost,
// reopened, statistics) the processing thread reads through health(), stats() and take_events().
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "headloc/io/frame_source.h"
#include "headloc/io/replay.h"
#include "headloc/monitor/metrics.h"

namespace headloc {

// One-slot mailbox between capture and processing. Live (lossless false) the newest pair wins:
// a pair overwritten before processing took it is counted. Lossless (--replay-rate max) put()
// waits until the slot is free, so every frame is processed.
class Mailbox {
 public:
  explicit Mailbox(bool lossless) : lossless_(lossless) {}
  // Returns false if closed or stopped. Only a newer frame replaces an untaken frame: the end of a
  // replay or a lost camera waits until processing has taken the last frame (else a fixed-rate
  // replay would lose its last frame, and a lost camera the frame before the loss), and nothing
  // replaces an untaken end or loss (its event and FAULT must not be lost).
  bool put(FrameRead item, const std::atomic<bool>& stop);
  // nullopt on timeout.
  std::optional<FrameRead> take(std::chrono::milliseconds timeout);
  void close();
  std::uint64_t overwritten();

 private:
  bool lossless_;
  std::mutex mutex_;
  std::condition_variable not_empty_, not_full_;
  FrameRead item_;
  bool full_ = false, closed_ = false;
  std::uint64_t overwritten_ = 0;
};

// An event of the capture thread for the processing thread to log (camera_recovered,
// camera_reopen_failed): its name and fields.
struct CaptureEvent {
  std::string name;
  nlohmann::ordered_json fields;
};

class CaptureThread {
 public:
  struct Options {
    bool lossless = false;  // the mailbox waits for processing (replay at max rate)
    // Makes a new source after the current one was lost (throws while it cannot); empty: a lost
    // source is the last item.
    std::function<std::unique_ptr<FrameSource>()> reopen_source;
    double reopen_min_s = 0.5;           // first delay before reopening, seconds
    double reopen_max_s = 5.0;           // largest delay, seconds
    ReplayRecorder* recorder = nullptr;  // every captured pair is written here (may be null)
  };
  static constexpr std::uint64_t kGoodFrames = 30;

  // on_error gets an exception outside the read (a failing close, stats, reopen bookkeeping),
  // which ends the thread (an exception escaping a thread would call std::terminate).
  CaptureThread(FrameSource& source, Options options,
                std::function<void(std::exception_ptr)> on_error);
  ~CaptureThread();  // stop()
  CaptureThread(const CaptureThread&) = delete;
  CaptureThread& operator=(const CaptureThread&) = delete;

  void start();
  // Stops and joins the thread (idempotent). The mailbox is closed: take() then only times out.
  void stop();
  std::optional<FrameRead> take(std::chrono::milliseconds timeout) {
    return mailbox_.take(timeout);
  }

  std::uint64_t mailbox_dropped() { return mailbox_.overwritten(); }
  SourceStats stats() const;
  CameraHealth health() const;
  std::vector<CaptureEvent> take_events();

 private:
  void run();
  // Reopens after a loss, with backoff, until it works or the thread stops. Returns the source.
  FrameSource* reopen(double& next_delay);
  void set_stats(const SourceStats& s);
  void event(std::string name, nlohmann::ordered_json fields);

  FrameSource& first_;
  Options options_;
  std::function<void(std::exception_ptr)> on_error_;
  Mailbox mailbox_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
  std::unique_ptr<FrameSource> reopened_;  // the source after the last reopen (capture thread)
  SourceStats retired_;                    // statistics of the sources closed before (capture)
  mutable std::mutex mutex_;               // guards what follows
  SourceStats stats_;
  CameraHealth health_;
  std::vector<CaptureEvent> events_;
};

}  // namespace headloc
