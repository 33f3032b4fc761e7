// MQTT output through libmosquitto.
//
// Topics (prefix from the config):
//   <prefix>/state   retained, QoS from the config: {"state": "STOP", "nearest_m": 0.84,
//                    "faults": [...], "frame": "0042", "t": 12.3} (and "separation": {...}
//                    with dynamic separation on, event_log.h); republished on every reconnect
//   <prefix>/event   the event log's lines (state changes, faults, tracks), not retained
//   <prefix>/metrics the metrics (metrics.h) every metrics period and on request, not retained
//   <prefix>/online  retained "true"; the broker publishes the will "false" if the monitor dies
//                    (a consumer trusts <prefix>/state only while <prefix>/online is "true")
//   <prefix>/command subscribed (QoS 1) on every connection: the payload `relearn_background`
//                    asks the monitor to re-learn the empty cell's background (take_relearn_
//                    request). A retained message is ignored (it would re-learn on every
//                    reconnect); any other payload is counted and ignored. Whoever may publish
//                    there can stop the robot and re-learn the background: restrict the topic
//                    with the broker's ACL.
//
// The network runs on the publisher's own thread: publish() only queues and never blocks the
// frame loop. A lost broker is reconnected with exponential backoff
// (reconnect_min_s doubling up to reconnect_max_s). While disconnected, events are dropped and
// counted (memory stays bounded); the state is kept and republished on reconnection, after
// anything libmosquitto resends from the lost connection, so the broker's retained state is always
// the newest one. Optional TLS (CA verified, optional client certificate) and user name/password.
// Failed connections (refused, TLS, authentication) are counted, kept in last_error() and written
// to stderr on attempts 1, 2, 4, 8, ... (a long outage stays a few lines).
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

#include "headloc/monitor/output_options.h"

struct mosquitto;
struct mosquitto_message;

namespace headloc {

class MqttPublisher {
 public:
  // Starts connecting (asynchronously: an unreachable broker is not an error, it is retried).
  // Throws OptionError/FileError for bad options or unreadable TLS or password files, Error if
  // the client cannot be created.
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

  // A relearn_background command received since the last call (several count as one).
  bool take_relearn_request() { return relearn_requested_.exchange(false); }
  std::uint64_t commands() const { return commands_; }          // accepted commands
  std::uint64_t bad_commands() const { return bad_commands_; }  // ignored (unknown, retained)

  // True once the broker accepted the connection and the current state was queued to it.
  bool connected() const { return connected_; }
  std::uint64_t connects() const { return connects_; }  // successful connections so far
  std::uint64_t dropped_events() const { return dropped_; }
  std::uint64_t published() const { return published_; }
  // Connection attempts that failed (refused, unreachable, TLS or authentication failure).
  std::uint64_t connect_failures() const { return attempts_failed_; }
  // Why the last attempt failed ("" before any failure), e.g. "refused by the broker: Connection
  // Refused: not authorised." or "TLS: ... certificate verify failed".
  std::string last_error() const;
  const MqttOptions& options() const { return options_; }

 private:
  static void on_connect(struct mosquitto* m, void* self, int rc);
  static void on_disconnect(struct mosquitto* m, void* self, int rc);
  static void on_log(struct mosquitto* m, void* self, int level, const char* text);
  static void on_message(struct mosquitto* m, void* self, const struct mosquitto_message* msg);
  void publish_state_locked();  // state_mutex_ held
  void publish_unretained(const char* suffix, const std::string& json);
  void connection_failed(const std::string& why, double next_retry_s);
  void network_loop();

  MqttOptions options_;
  struct mosquitto* mosq_ = nullptr;
  // Held across the read of state_json_ and its mosquitto_publish, by both threads, so the order
  // of state messages on the wire is the order of publish_state() calls (no stale overwrite).
  std::mutex state_mutex_;
  std::string state_json_;
  std::atomic<bool> connected_{false};
  bool connack_ok_ = false;     // network thread only: CONNACK accepted in this mosquitto_loop call
  std::string last_log_error_;  // network thread only: libmosquitto's last error-level log line
  mutable std::mutex error_mutex_;
  std::string last_error_;
  std::atomic<std::uint64_t> connects_{0}, dropped_{0}, published_{0}, attempts_failed_{0};
  std::atomic<bool> stop_{false};
  std::atomic<bool> relearn_requested_{false};
  std::atomic<std::uint64_t> commands_{0}, bad_commands_{0};
  std::thread thread_;
};

}  // namespace headloc
