#include "headloc/monitor/capture_thread.h"

#include <algorithm>
#include <utility>

#include "headloc/core/format.h"

namespace headloc {

namespace {

using Clock = std::chrono::steady_clock;

SourceStats operator+(SourceStats a, const SourceStats& b) {
  a.delivered += b.delivered;
  a.dropped += b.dropped;
  a.unpaired += b.unpaired;
  a.driver_dropped += b.driver_dropped;
  return a;
}

// Sleeps up to seconds, waking early when stop is set.
void sleep_unless(const std::atomic<bool>& stop, double seconds) {
  const auto end = Clock::now() + std::chrono::duration<double>(seconds);
  while (!stop && Clock::now() < end)
    std::this_thread::sleep_for(
        std::min<Clock::duration>(std::chrono::milliseconds(20),
                                  std::chrono::duration_cast<Clock::duration>(end - Clock::now())));
}

}  // namespace

bool Mailbox::put(FrameRead item, const std::atomic<bool>& stop) {
  std::unique_lock<std::mutex> lock(mutex_);
  const auto must_wait = [&] {
    return full_ && (lossless_ || item.status != ReadStatus::kFrame ||
                     item_.status != ReadStatus::kFrame);  // nor replaces an untaken loss
  };
  while (must_wait() && !closed_ && !stop) not_full_.wait_for(lock, std::chrono::milliseconds(50));
  if (closed_ || stop) return false;
  if (full_) ++overwritten_;
  item_ = std::move(item);
  full_ = true;
  not_empty_.notify_one();
  return true;
}

std::optional<FrameRead> Mailbox::take(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(mutex_);
  if (!not_empty_.wait_for(lock, timeout, [&] { return full_; })) return std::nullopt;
  full_ = false;
  not_full_.notify_one();
  return std::move(item_);
}

void Mailbox::close() {
  std::lock_guard<std::mutex> lock(mutex_);
  closed_ = true;
  not_full_.notify_all();
}

std::uint64_t Mailbox::overwritten() {
  std::lock_guard<std::mutex> lock(mutex_);
  return overwritten_;
}

CaptureThread::CaptureThread(FrameSource& source, Options options,
                             std::function<void(std::exception_ptr)> on_error)
    : first_(source),
      options_(std::move(options)),
      on_error_(std::move(on_error)),
      mailbox_(options_.lossless) {
  stats_ = first_.stats();
}

CaptureThread::~CaptureThread() { stop(); }

void CaptureThread::start() {
  thread_ = std::thread([this] { run(); });
}

void CaptureThread::stop() {
  stop_ = true;
  mailbox_.close();
  if (thread_.joinable()) thread_.join();
}

SourceStats CaptureThread::stats() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return stats_;
}

CameraHealth CaptureThread::health() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return health_;
}

std::vector<CaptureEvent> CaptureThread::take_events() {
  std::lock_guard<std::mutex> lock(mutex_);
  return std::exchange(events_, {});
}

void CaptureThread::set_stats(const SourceStats& s) {
  std::lock_guard<std::mutex> lock(mutex_);
  stats_ = s;
}

void CaptureThread::event(std::string name, nlohmann::ordered_json fields) {
  std::lock_guard<std::mutex> lock(mutex_);
  events_.push_back({std::move(name), std::move(fields)});
}

void CaptureThread::run() {
  try {
    FrameSource* source = &first_;
    bool source_closed = false;  // source is closed (its stats are in retired_)
    double next_delay = options_.reopen_min_s;
    std::uint64_t good_frames = 0;
    while (!stop_) {
      FrameRead r;
      try {
        r = source->read(std::chrono::milliseconds(100));
      } catch (const std::exception& e) {
        r.status = ReadStatus::kLost;
        r.message = e.what();
      }
      set_stats(retired_ + source->stats());
      if (r.status == ReadStatus::kTimeout) continue;
      if (r.status == ReadStatus::kFrame && ++good_frames >= kGoodFrames)
        next_delay = options_.reopen_min_s;
      if (r.status == ReadStatus::kFrame && options_.recorder) {
        try {
          options_.recorder->write(r.frame);
        } catch (const std::exception&) {
          // A full disk must not stop the monitor; the recording simply ends.
        }
      }
      const bool lost = r.status == ReadStatus::kLost;
      const bool last = r.status == ReadStatus::kEnd || (lost && !options_.reopen_source);
      if (lost) {
        std::lock_guard<std::mutex> lock(mutex_);
        health_.lost = true;
        ++health_.losses;
        health_.reason = r.message;
      }
      if (!mailbox_.put(std::move(r), stop_) || last) break;
      if (!lost) continue;
      // Close the lost source first: a V4L2 device node is given back to a replugged camera only
      // once nobody holds it. Then reopen with backoff until it is back or the run stops.
      retired_ = retired_ + source->stats();
      source->close();
      source_closed = true;
      FrameSource* fresh = reopen(next_delay);
      if (!fresh) break;
      source = fresh;
      source_closed = false;
      good_frames = 0;
    }
    set_stats(source_closed ? retired_ : retired_ + source->stats());
  } catch (...) {
    on_error_(std::current_exception());
  }
}

FrameSource* CaptureThread::reopen(double& next_delay) {
  const auto lost_at = Clock::now();
  double delay = next_delay;
  for (std::uint64_t attempt = 1; !stop_; ++attempt) {
    sleep_unless(stop_, delay);
    if (stop_) break;
    try {
      std::unique_ptr<FrameSource> fresh = options_.reopen_source();
      reopened_ = std::move(fresh);  // destroys the previous reopened source (closed)
      set_stats(retired_ + reopened_->stats());
      {
        std::lock_guard<std::mutex> lock(mutex_);
        health_.lost = false;
        ++health_.recoveries;
      }
      next_delay = std::min(2 * delay, options_.reopen_max_s);
      const double after_s = std::chrono::duration<double>(Clock::now() - lost_at).count();
      event("camera_recovered", {{"attempts", attempt},
                                 {"after_s", round_to(after_s, 2)},
                                 {"source", reopened_->describe()}});
      return reopened_.get();
    } catch (const std::exception& e) {
      {
        std::lock_guard<std::mutex> lock(mutex_);
        ++health_.reopen_failures;
      }
      delay = std::min(2 * delay, options_.reopen_max_s);
      if ((attempt & (attempt - 1)) == 0)  // 1, 2, 4, 8, ...: bounded log for long outages
        event("camera_reopen_failed",
              {{"attempt", attempt}, {"error", e.what()}, {"next_retry_s", round_to(delay, 2)}});
    }
  }
  return nullptr;
}

}  // namespace headloc
