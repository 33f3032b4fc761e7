#include "headloc/monitor/mqtt_publisher.h"

#include <mosquitto.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>

#include "headloc/core/error.h"

namespace headloc {

namespace {

// OpenSSL asks this for a pass phrase of an encrypted client key. Answering none makes loading
// such a key fail (reported as a TLS error) instead of OpenSSL prompting on a terminal, which would
// hold the network thread forever.
int no_passphrase(char* /*buf*/, int /*size*/, int /*rwflag*/, void* /*userdata*/) { return 0; }

constexpr int kSslVerifyPeer = 1;  // SSL_VERIFY_PEER, without including OpenSSL here

}  // namespace

MqttPublisher::MqttPublisher(MqttOptions options) : options_(std::move(options)) {
  options_.validate();
  const std::string password = options_.resolved_password();
  mosquitto_lib_init();  // reference counted by libmosquitto
  const std::string id =
      options_.client_id.empty() ? "headloc-" + options_.topic_prefix : options_.client_id;
  mosq_ = mosquitto_new(id.c_str(), true, this);
  if (!mosq_) {
    mosquitto_lib_cleanup();
    throw Error("outputs.mqtt: cannot create an MQTT client");
  }
  auto fail = [&](const std::string& what, int rc) {
    mosquitto_destroy(mosq_);
    mosquitto_lib_cleanup();
    throw Error("outputs.mqtt: " + what + ": " + mosquitto_strerror(rc));
  };
  if (!options_.tls_ca_file.empty()) {
    const char* cert = options_.tls_cert_file.empty() ? nullptr : options_.tls_cert_file.c_str();
    const char* key = options_.tls_key_file.empty() ? nullptr : options_.tls_key_file.c_str();
    int rc =
        mosquitto_tls_set(mosq_, options_.tls_ca_file.c_str(), nullptr, cert, key, &no_passphrase);
    if (rc != MOSQ_ERR_SUCCESS)
      fail("cannot use the TLS files ('" + options_.tls_ca_file + "')", rc);
    // Verify the broker's certificate and its host name: never "insecure".
    rc = mosquitto_tls_opts_set(mosq_, kSslVerifyPeer, nullptr, nullptr);
    if (rc == MOSQ_ERR_SUCCESS) rc = mosquitto_tls_insecure_set(mosq_, false);
    if (rc != MOSQ_ERR_SUCCESS) fail("cannot set the TLS options", rc);
  }
  if (!options_.username.empty()) {
    const int rc = mosquitto_username_pw_set(mosq_, options_.username.c_str(),
                                             password.empty() ? nullptr : password.c_str());
    if (rc != MOSQ_ERR_SUCCESS) fail("cannot set the user name", rc);
  }
  const std::string online = options_.topic_prefix + "/online";
  mosquitto_will_set(mosq_, online.c_str(), 5, "false", options_.qos, true);
  mosquitto_connect_callback_set(mosq_, &MqttPublisher::on_connect);
  mosquitto_disconnect_callback_set(mosq_, &MqttPublisher::on_disconnect);
  mosquitto_log_callback_set(mosq_, &MqttPublisher::on_log);
  mosquitto_message_callback_set(mosq_, &MqttPublisher::on_message);
  // The network runs on our own thread (not mosquitto_loop_start): libmosquitto's loop does not
  // retry a first connection that failed, and we want the backoff under our control.
  mosquitto_threaded_set(mosq_, true);
  thread_ = std::thread([this] { network_loop(); });
}

std::string MqttPublisher::last_error() const {
  std::lock_guard<std::mutex> lock(error_mutex_);
  return last_error_;
}

void MqttPublisher::connection_failed(const std::string& why, double next_retry_s) {
  const std::uint64_t n = ++attempts_failed_;
  {
    std::lock_guard<std::mutex> lock(error_mutex_);
    last_error_ = why;
  }
  // Attempts 1, 2, 4, 8, ...: a broker that stays away (or refuses us) costs a few lines.
  if ((n & (n - 1)) == 0)
    std::fprintf(stderr,
                 "mqtt: cannot connect to %s:%d: %s (failed attempt %llu, next in %.0f s)\n",
                 options_.host.c_str(), options_.port, why.c_str(),
                 static_cast<unsigned long long>(n), next_retry_s);
}

void MqttPublisher::network_loop() {
  using Clock = std::chrono::steady_clock;
  bool have_socket = false, first = true;
  double delay_s = options_.reconnect_min_s;
  auto next_try = Clock::now();
  auto describe = [this](int rc, int err) -> std::string {
    if (rc == MOSQ_ERR_ERRNO) return std::strerror(err);
    std::lock_guard<std::mutex> lock(error_mutex_);
    if (!last_log_error_.empty()) return last_log_error_;  // TLS details, refusal reason
    return mosquitto_strerror(rc);
  };
  auto retry_later = [&](const std::string& why) {
    connection_failed(why, delay_s);
    next_try = Clock::now() + std::chrono::milliseconds(static_cast<long>(delay_s * 1000));
    delay_s = std::min<double>(delay_s * 2, options_.reconnect_max_s);
  };
  while (!stop_) {
    if (!have_socket) {
      if (Clock::now() < next_try) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        continue;
      }
      {
        std::lock_guard<std::mutex> lock(error_mutex_);
        last_log_error_.clear();
      }
      // Non-blocking connects: an unreachable host never holds the thread (nor the destructor)
      // for the TCP timeout; mosquitto_loop completes the connection.
      const int rc = first ? mosquitto_connect_async(mosq_, options_.host.c_str(), options_.port,
                                                     options_.keepalive_s)
                           : mosquitto_reconnect_async(mosq_);
      const int err = errno;
      if (rc == MOSQ_ERR_SUCCESS) {
        first = false;
        have_socket = true;
      } else {
        if (rc != MOSQ_ERR_INVAL) first = false;
        retry_later(describe(rc, err));
      }
      continue;
    }
    connack_ok_ = false;
    const int rc = mosquitto_loop(mosq_, 50, 1);
    const int err = errno;
    if (rc == MOSQ_ERR_SUCCESS && connack_ok_) {
      // The broker accepted us. libmosquitto has, within that same mosquitto_loop call, resent
      // the QoS>0 messages still unacknowledged from the lost connection (an older state among
      // them). Queue the current state only now, after them, so the broker retains the newest
      // state, never a stale one (publishing from on_connect lost that race).
      const std::string online = options_.topic_prefix + "/online";
      mosquitto_publish(mosq_, nullptr, online.c_str(), 4, "true", options_.qos, true);
      // A clean session forgets subscriptions: subscribe again on every connection.
      const std::string command = options_.topic_prefix + "/command";
      mosquitto_subscribe(mosq_, nullptr, command.c_str(), 1);
      {
        std::lock_guard<std::mutex> lock(state_mutex_);
        publish_state_locked();
        connected_ = true;  // under the lock: a concurrent publish_state() queues after this one
      }
      ++connects_;
      delay_s = options_.reconnect_min_s;  // backoff restarts only after an accepted connection
      {
        std::lock_guard<std::mutex> lock(error_mutex_);
        if (!last_error_.empty())
          std::fprintf(stderr, "mqtt: connected to %s:%d\n", options_.host.c_str(), options_.port);
        last_error_.clear();
      }
    }
    if (rc != MOSQ_ERR_SUCCESS) {
      const bool was_connected = connected_.exchange(false);
      have_socket = false;
      const std::string why = describe(rc, err);
      if (was_connected) {
        std::fprintf(stderr, "mqtt: connection to %s:%d lost: %s\n", options_.host.c_str(),
                     options_.port, why.c_str());
        next_try = Clock::now() + std::chrono::milliseconds(static_cast<long>(delay_s * 1000));
      } else {
        retry_later(why);
      }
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
  if (rc != 0) {
    std::lock_guard<std::mutex> lock(self->error_mutex_);
    self->last_log_error_ = std::string("refused by the broker: ") + mosquitto_connack_string(rc);
    return;
  }
  // Nothing is published from here: network_loop() does it once this mosquitto_loop call is over.
  self->connack_ok_ = true;
}

void MqttPublisher::on_message(struct mosquitto* /*m*/, void* self_ptr,
                               const struct mosquitto_message* msg) {
  auto* self = static_cast<MqttPublisher*>(self_ptr);
  // Network thread. Only <prefix>/command is subscribed; a retained command would act again on
  // every reconnect, so only a live one counts.
  const std::string payload = msg->payloadlen > 0 && msg->payload
                                  ? std::string(static_cast<const char*>(msg->payload),
                                                static_cast<std::size_t>(msg->payloadlen))
                                  : std::string();
  if (!msg->retain && payload == "relearn_background") {
    ++self->commands_;
    self->relearn_requested_ = true;
  } else {
    ++self->bad_commands_;
  }
}

void MqttPublisher::on_disconnect(struct mosquitto* /*m*/, void* self_ptr, int /*rc*/) {
  static_cast<MqttPublisher*>(self_ptr)->connected_ = false;
}

void MqttPublisher::on_log(struct mosquitto* /*m*/, void* self_ptr, int level, const char* text) {
  // May run on the frame thread too (libmosquitto logs inside mosquitto_publish): keep it short.
  if (!(level & MOSQ_LOG_ERR) || !text) return;
  auto* self = static_cast<MqttPublisher*>(self_ptr);
  std::lock_guard<std::mutex> lock(self->error_mutex_);
  if (self->last_log_error_.rfind("refused by the broker", 0) != 0) self->last_log_error_ = text;
}

void MqttPublisher::publish_state_locked() {
  if (state_json_.empty()) return;
  const std::string topic = options_.topic_prefix + "/state";
  if (mosquitto_publish(mosq_, nullptr, topic.c_str(), static_cast<int>(state_json_.size()),
                        state_json_.data(), options_.qos, true) == MOSQ_ERR_SUCCESS)
    ++published_;
}

void MqttPublisher::publish_state(const std::string& json) {
  std::lock_guard<std::mutex> lock(state_mutex_);
  state_json_ = json;
  if (connected_) publish_state_locked();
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
