// Options of the monitor's network outputs. Every listener binds to 127.0.0.1 unless told
// otherwise; the broker address defaults to the local host too.
#pragma once

#include <string>

namespace headloc {

struct MqttOptions {
  std::string host = "127.0.0.1";              // broker host name or address
  int port = 1883;                             // broker port, 1 to 65535
  std::string topic_prefix = "headloc/cell1";  // topics: <prefix>/state, /event, /online; no
                                               // wildcards (+ #), no leading or trailing '/'
  int qos = 1;                                 // MQTT quality of service, 0 to 2
  std::string client_id;                       // empty: "headloc-" + topic prefix
  int keepalive_s = 10;                        // keep-alive, seconds, [5, 3600]
  int reconnect_min_s = 1;   // first reconnect delay, seconds, [1, reconnect_max_s]
  int reconnect_max_s = 16;  // largest reconnect delay (exponential backoff), [1, 3600]
  void validate() const;
};

struct ModbusOptions {
  std::string bind_address = "127.0.0.1";  // IPv4 address to listen on ("0.0.0.0" = all)
  int port = 1502;      // TCP port, 1 to 65535 (502 needs CAP_NET_BIND_SERVICE); 0 = any free
  int unit_id = 1;      // Modbus unit (slave) id answered, 0 to 247 (requests for 0 and 255 too)
  int max_clients = 4;  // simultaneous TCP clients, [1, 32]
  void validate() const;
};

}  // namespace headloc
