#include "headloc/monitor/mqtt_publisher.h"

#include <mosquitto.h>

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
  mosquitto_reconnect_delay_set(mosq_, static_cast<unsigned>(options_.reconnect_min_s),
                                static_cast<unsigned>(options_.reconnect_max_s), true);
  // An unreachable broker is fine here: the network thread keeps retrying with backoff.
  mosquitto_connect_async(mosq_, options_.host.c_str(), options_.port, options_.keepalive_s);
  if (mosquitto_loop_start(mosq_) != MOSQ_ERR_SUCCESS) {
    mosquitto_destroy(mosq_);
    mosquitto_lib_cleanup();
    throw Error("outputs.mqtt: cannot start the MQTT network thread");
  }
}

MqttPublisher::~MqttPublisher() {
  if (connected_) {
    const std::string online = options_.topic_prefix + "/online";
    mosquitto_publish(mosq_, nullptr, online.c_str(), 5, "false", options_.qos, true);
  }
  mosquitto_disconnect(mosq_);
  mosquitto_loop_stop(mosq_, true);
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

void MqttPublisher::publish_event(const std::string& json) {
  if (!connected_) {
    ++dropped_;
    return;
  }
  const std::string topic = options_.topic_prefix + "/event";
  if (mosquitto_publish(mosq_, nullptr, topic.c_str(), static_cast<int>(json.size()), json.data(),
                        options_.qos, false) == MOSQ_ERR_SUCCESS)
    ++published_;
  else
    ++dropped_;
}

}  // namespace headloc
