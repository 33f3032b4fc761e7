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
  // Authentication: a user name, and its password given either inline or (better: a config file
  // gets committed, a password in it leaks) as a file whose first line is the password.
  std::string username;       // empty: no user name (then no password either)
  std::string password;       // at most one of password and password_file
  std::string password_file;  // the config loader resolves it relative to the config file
  // TLS: on when tls_ca_file is set. The broker's certificate is always verified against the CA,
  // host name included (there is no "insecure" switch). A client certificate is optional and
  // needs its key (unencrypted PEM: nothing may wait for a pass phrase on a terminal).
  std::string tls_ca_file;    // CA certificate(s), PEM
  std::string tls_cert_file;  // client certificate, PEM (with tls_key_file)
  std::string tls_key_file;   // client private key, PEM (with tls_cert_file)
  // Throws OptionError for a bad value, FileError naming the file for a CA, certificate, key or
  // password file that cannot be read.
  void validate() const;
  // The password: `password`, or the first line of `password_file` (FileError if unreadable or
  // empty). Empty when neither is set.
  std::string resolved_password() const;
};

// The Modbus TCP server (modbus_server.h). No client can hold the frame loop or the watchdog:
// sockets are non-blocking, a client whose replies would block is dropped, and the timeouts and
// the client cap below bound what idle, slow and dripping clients can hold.
struct ModbusOptions {
  std::string bind_address = "127.0.0.1";  // IPv4 address to listen on; outside 127.0.0.0/8
                                           // ("0.0.0.0" = all) only with allow_remote
  bool allow_remote = false;  // true: a non-loopback bind_address is allowed (with a warning:
                              // anyone on that network can read the state and write the reset)
  int port = 1502;            // TCP port, 1 to 65535 (502 needs CAP_NET_BIND_SERVICE); 0 = any free
  int unit_id = 1;      // the only Modbus unit id answered, 0 to 247 or 255; a request for any
                        // other id gets exception 0x0B (gateway target failed to respond)
  int max_clients = 4;  // simultaneous TCP clients, [1, 32]; one more connection drops the
                        // client idle the longest (never-served clients first)
  int client_timeout_ms = 1000;  // a request must be complete this long after its first byte,
                                 // or the client is dropped, [10, 60000]
  int idle_timeout_s = 30;       // a client without a complete request for this long is dropped,
                                 // seconds, [1, 86400]
  std::string reset_client_address;  // "" = any client; else only this IPv4 address may write
                                     // the reset coil (others get exception 2)
  int reset_max_press_ms = 5000;     // a reset press (coil 8 held at 1) longer than this is void:
                                     // its release resets nothing (a stuck button), [100, 600000]
  void validate() const;
};

// True for an IPv4 address in 127.0.0.0/8 (dotted decimal).
bool is_loopback_ipv4(const std::string& address);
// The warning the program prints when the Modbus server listens beyond loopback (allow_remote),
// naming the risk; empty for a loopback bind_address.
std::string modbus_remote_warning(const ModbusOptions& options);

}  // namespace headloc
