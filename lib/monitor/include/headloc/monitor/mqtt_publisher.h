// MQTT output through libmosquitto.
//
// Topics (prefix from the config):
//   <prefix>/state   retained, QoS from the config: {"state": "STOP", "nearest_m": 0.84,
//                    "faults": [...], "t": 12.3, "frame": "0042"}; republished on every reconnect
//   <prefix>/event   the event log's lines (state changes, faults, tracks), not retained
//   <prefix>/metrics the metrics (metrics.h) every metrics period and on request, not retained
//   <prefix>/online  retained "true"; the broker publishes the will "false" if the monitor dies
//
// The network runs on the publisher's own thread: publish() only queues and never blocks the
// frame loop. A lost broker is reconnected with exponential backoff
// (reconnect_min_s doubling up to reconnect_max_s). While disconnected, events are dropped and
// counted (memory stays bounded); the state is kept and republished on reconnection.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

#include "headloc/monitor/output_options.h"

struct mosquitto;

namespace headloc {

class MqttPublisher {
 public:
  // Starts connecting (asynchronously: an unreachable broker is not an error, it is retried).
  // Throws Error if the client cannot be created (bad options, out of memory).
  explicit MqttPublisher(MqttOptions options);
  ~MqttPublisher();
  MqttPublisher(const MqttPublisher&) = delete;
  MqttPublisher& operator=(const MqttPublisher&) = delete;

  // Sets and publishes (retained) the current state message (a JSON object).
  void publish_state(const std::string& json);
  // Publishes an event (a JSON object); dropped and counted while disconnected.
  void publish_event(const std::string& json);
  // Publishes a metrics object on <prefix>/metrics; dropped and counted while disconnected.
  void publish_metrics(const std::string& json);

  bool connected() const { return connected_; }
  std::uint64_t connects() const { return connects_; }  // successful connections so far
  std::uint64_t dropped_events() const { return dropped_; }
  std::uint64_t published() const { return published_; }
  const MqttOptions& options() const { return options_; }

 private:
  static void on_connect(struct mosquitto* m, void* self, int rc);
  static void on_disconnect(struct mosquitto* m, void* self, int rc);
  void publish_retained_state();
  void publish_unretained(const char* suffix, const std::string& json);
  void network_loop();

  MqttOptions options_;
  struct mosquitto* mosq_ = nullptr;
  std::mutex state_mutex_;
  std::string state_json_;
  std::atomic<bool> connected_{false};
  std::atomic<std::uint64_t> connects_{0}, dropped_{0}, published_{0}, attempts_failed_{0};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace headloc
