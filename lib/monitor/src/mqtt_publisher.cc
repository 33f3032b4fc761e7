#include "headloc/monitor/mqtt_publisher.h"

#include <mosquitto.h>

#include <algorithm>
#include <chrono>

#include "headloc/core/error.h"

namespace headloc {

MqttPublisher::MqttPublisher(MqttOptions options) : options_(std::move(options)) {
  options_.validate();
  mosquitto_lib_init();  // reference counted by libmosquitto
  const std::string id =
      options_.client_id.empty() ? "headloc-" + options_.topic_prefix : options_.client_id;
  mosq_ = mosquitto_new(id.c_str(), true, this);
  if (!mosq_) {
    mosquitto_lib_cleanup();
    throw Error("outputs.mqtt: cannot create an MQTT client");
  }
  const std::string online = options_.topic_prefix + "/online";
  mosquitto_will_set(mosq_, online.c_str(), 5, "false", options_.qos, true);
  mosquitto_connect_callback_set(mosq_, &MqttPublisher::on_connect);
  mosquitto_disconnect_callback_set(mosq_, &MqttPublisher::on_disconnect);
  // The network runs on our own thread (not mosquitto_loop_start): libmosquitto's loop does not
  // retry a first connection that failed, and we want the backoff under our control.
  mosquitto_threaded_set(mosq_, true);
  thread_ = std::thread([this] { network_loop(); });
}

void MqttPublisher::network_loop() {
  using Clock = std::chrono::steady_clock;
  bool have_socket = false, first = true;
  double delay_s = options_.reconnect_min_s;
  auto next_try = Clock::now();
  while (!stop_) {
    if (!have_socket) {
      if (Clock::now() < next_try) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        continue;
      }
      // Non-blocking connects: an unreachable host never holds the thread (nor the destructor)
      // for the TCP timeout; mosquitto_loop completes the connection.
      const int rc = first ? mosquitto_connect_async(mosq_, options_.host.c_str(), options_.port,
                                                     options_.keepalive_s)
                           : mosquitto_reconnect_async(mosq_);
      if (rc == MOSQ_ERR_SUCCESS) {
        first = false;
        have_socket = true;
        delay_s = options_.reconnect_min_s;
      } else {
        if (rc != MOSQ_ERR_INVAL) first = false;
        ++attempts_failed_;
        next_try = Clock::now() + std::chrono::milliseconds(static_cast<long>(delay_s * 1000));
        delay_s = std::min<double>(delay_s * 2, options_.reconnect_max_s);
      }
      continue;
    }
    const int rc = mosquitto_loop(mosq_, 50, 1);
    if (rc != MOSQ_ERR_SUCCESS) {
      have_socket = false;
      connected_ = false;
      next_try = Clock::now() + std::chrono::milliseconds(static_cast<long>(delay_s * 1000));
      delay_s = std::min<double>(delay_s * 2, options_.reconnect_max_s);
    }
  }
  if (have_socket) {
    if (connected_) {
      const std::string online = options_.topic_prefix + "/online";
      mosquitto_publish(mosq_, nullptr, online.c_str(), 5, "false", options_.qos, true);
    }
    mosquitto_disconnect(mosq_);
    for (int i = 0; i < 5; ++i) mosquitto_loop(mosq_, 20, 1);  // flush the disconnect
  }
}

MqttPublisher::~MqttPublisher() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  mosquitto_destroy(mosq_);
  mosquitto_lib_cleanup();
}

void MqttPublisher::on_connect(struct mosquitto* /*m*/, void* self_ptr, int rc) {
  auto* self = static_cast<MqttPublisher*>(self_ptr);
  if (rc != 0) return;
  self->connected_ = true;
  ++self->connects_;
  const std::string online = self->options_.topic_prefix + "/online";
  mosquitto_publish(self->mosq_, nullptr, online.c_str(), 4, "true", self->options_.qos, true);
  self->publish_retained_state();
}

void MqttPublisher::on_disconnect(struct mosquitto* /*m*/, void* self_ptr, int /*rc*/) {
  static_cast<MqttPublisher*>(self_ptr)->connected_ = false;
}

void MqttPublisher::publish_retained_state() {
  std::string json;
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    json = state_json_;
  }
  if (json.empty()) return;
  const std::string topic = options_.topic_prefix + "/state";
  if (mosquitto_publish(mosq_, nullptr, topic.c_str(), static_cast<int>(json.size()), json.data(),
                        options_.qos, true) == MOSQ_ERR_SUCCESS)
    ++published_;
}

void MqttPublisher::publish_state(const std::string& json) {
  {
    std::lock_guard<std::mutex> lock(state_mutex_);
    state_json_ = json;
  }
  if (connected_) publish_retained_state();
}

void MqttPublisher::publish_event(const std::string& json) { publish_unretained("/event", json); }

void MqttPublisher::publish_metrics(const std::string& json) {
  publish_unretained("/metrics", json);
}

void MqttPublisher::publish_unretained(const char* suffix, const std::string& json) {
  if (!connected_) {
    ++dropped_;
    return;
  }
  const std::string topic = options_.topic_prefix + suffix;
  if (mosquitto_publish(mosq_, nullptr, topic.c_str(), static_cast<int>(json.size()), json.data(),
                        options_.qos, false) == MOSQ_ERR_SUCCESS)
    ++published_;
  else
    ++dropped_;
}

}  // namespace headloc
